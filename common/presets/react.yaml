# Reaction (issue 15): every pillar also runs as soon as a new input arrives, not only on its sample time.
# Layered over the defaults (`pillars run SCENARIO --config common/presets/react.yaml`, or PILLARS_CONFIG): the
# paper's sample times stay the ticks; camera -> control_cmds p99 fell from about 1.2 s to under 0.15 s in the
# person scenarios (docs/latency.md).  Not the default yet: the scenario suite has not been run through with it
# in full (one two_persons run of 46 collided, docs/latency.md).
perception: {react: true}
estimation: {mapping: {react: true}}
prediction: {react: true}
planning: {react: true}
control: {react: true}
