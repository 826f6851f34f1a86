"""`pillars replay REC.mcap`: republish a recording on the bus, or replay one pillar against it.

* `pillars replay REC.mcap [--rate R] [--loop] [--keys ...]` republishes the recorded payloads with the
  recorded timing and the recorded time on <namespace>/@clock (playback.py).
* `pillars replay REC.mcap --service NAME` starts the real pillar in lockstep, feeds it its recorded inputs,
  ticks its loops at the recorded tick times and diffs its outputs with tolerances (service.py).

The package:
  entries.py   one ReplayEntry per pillar: what the replay knows of it beyond the process table
  schedule.py  the ticks (one per recorded output) and their places among the inputs
  driver.py    ClockDriver: the replay's side of common.clock's driven modes
  compare.py   the field-by-field comparison with tolerances
  service.py   replay_service, ReplayResult/TopicResult
  playback.py  republish
  cli.py       register(sub): the `pillars replay` command

(The functions compare.compare and schedule.schedule are not re-exported: their names are their modules'.)
"""
from pillars.tools.replay.cli import register
from pillars.tools.replay.driver import ClockDriver
from pillars.tools.replay.entries import ENTRIES, ReplayEntry, entry
from pillars.tools.replay.playback import republish
from pillars.tools.replay.schedule import Tick
from pillars.tools.replay.service import ReplayResult, TopicResult, replay_service

__all__ = ["ENTRIES", "ClockDriver", "ReplayEntry", "ReplayResult", "Tick", "TopicResult", "entry", "register",
           "replay_service", "republish"]
