"""Configuration: one validated file; a bad value stops the service with a message naming the field."""
import subprocess
import sys

import pytest
import yaml

from common.config import DEFAULT_CONFIG_PATH, ConfigError, PillarsConfig, load_config


def _leaves(model, prefix=""):
    from pydantic import BaseModel
    for name in type(model).model_fields:
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            yield from _leaves(value, f"{prefix}{name}.")
        else:
            yield f"{prefix}{name}"


def _flat(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flat(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}"


def test_default_file_holds_every_parameter():
    data = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
    assert set(_flat(data)) == set(_leaves(PillarsConfig()))
    assert load_config() == PillarsConfig()


def test_paper_defaults():
    c = load_config()
    assert c.robot.wheelbase == 0.57 and c.robot.v_max_physical == 2.0       # Table 13
    assert c.control.n_horizon == 6                                          # 1.5 s / 0.25 s
    assert (c.control.w_q, c.control.w_dr) == (0.55, 0.45)                   # §b.2 paper-era
    assert c.planning.max_iter == 700 and c.planning.d_max == 0.2
    assert c.planning.work_area == (0.0, 3.0, -1.0, 1.0)                     # §4.2


@pytest.mark.parametrize("override, field", [
    ({"control": {"dt": -1}}, "control.dt"),
    ({"control": {"w_q": 0.9}}, "control"),                 # w_q + w_dr != 1
    ({"control": {"q": [0.5, 0.5, 0.5]}}, "control"),
    ({"planning": {"speed": "fast"}}, "planning.speed"),
    ({"planning": {"work_area": [3, 0, -1, 1]}}, "planning"),
    ({"robot": {"v_max": 5.0}}, "robot"),
    ({"perception": {"algo": "openpifpaf"}}, "perception.algo"),
    ({"planning": {"max_iterations": 10}}, "planning.max_iterations"),   # misspelt key
])
def test_bad_values_name_the_field(override, field):
    with pytest.raises(ConfigError) as e:
        load_config(overrides=override)
    assert field in str(e.value)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    p = tmp_path / "bad.yaml"
    p.write_text("control: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(p)


def test_service_exits_with_message_on_bad_config(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("control:\n  dt: 0\n")
    r = subprocess.run([sys.executable, "-m", "pillars.system.router", "--config", str(p)], capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 2
    assert "control.dt" in r.stderr


def test_rewriting_the_defaults_keeps_the_comments_written_into_them():
    """`python -m common.config --write-defaults` rewrites common/pillars.yaml from the models; the comments added
    by hand after values (robot.app_loop, planning.max_iter_unfound, ...) were lost by it once."""
    from common.config import DEFAULT_CONFIG_PATH, DEFAULTS_HEADER, PillarsConfig, dump_config, keep_comments
    text = DEFAULT_CONFIG_PATH.read_text()
    assert keep_comments(text, DEFAULTS_HEADER + dump_config(PillarsConfig())) == text
    old = "a:\n  b: 1   # why b\n  c:\n    b: 2  # another b\nd: 3 # d\n"
    new = "a:\n  b: 5\n  c:\n    b: 2\n    e: 7\nd: 4\n"
    assert keep_comments(old, new) == "a:\n  b: 5   # why b\n  c:\n    b: 2  # another b\n    e: 7\nd: 4 # d\n"


def test_the_react_preset_turns_every_reacting_loop_on_and_nothing_else():
    """common/presets/react.yaml (issue 15) is layered over the defaults: each topic table entry with a
    react_param reacts, and every other parameter is the default's."""
    from pathlib import Path
    from common.topics import TOPICS, reacts
    preset = Path(DEFAULT_CONFIG_PATH).parent / "presets" / "react.yaml"
    c, d = load_config(preset), PillarsConfig()
    reacting = {n for n, t in TOPICS.items() if t.react_param}
    assert reacting == {"bboxes", "map_obj", "t_obj", "path", "control_cmds"}
    assert all(reacts(n, c) for n in reacting) and not any(reacts(n, d) for n in reacting)
    flip = {t.react_param for t in TOPICS.values() if t.react_param}
    assert {k for k in _leaves(c) if _get(c, k) != _get(d, k)} == flip


def _get(cfg, dotted):
    for part in dotted.split("."):
        cfg = getattr(cfg, part)
    return cfg
