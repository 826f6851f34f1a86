"""The topic table: every Table 1 connection, once, consistent with the process table and the config."""
from common.config import PillarsConfig
from pillars.system.processes import PROCESSES
from common.topics import TOPICS, by_key, topic

TABLE1 = ["camera", "bboxes", "p_obj", "x_imu", "x_v", "map_obj", "t_obj", "path", "control_cmds"]


ADDED = ["safety"]          # topics the project added after Table 1 (issue 11), numbered on from 10


def test_table1_complete_and_ordered():
    assert list(TOPICS) == TABLE1 + ADDED
    assert [t.n for t in TOPICS.values()] == list(range(1, 10 + len(ADDED)))


def test_keys_under_namespace():
    assert topic("x_v").key() == "loomo/x_v"
    assert topic("path").key("robots/loomo2") == "robots/loomo2/path"
    assert by_key("loomo/control_cmds").name == "control_cmds"


def test_publishers_and_subscribers_are_processes():
    names = {p.name for p in PROCESSES}
    for t in TOPICS.values():
        assert t.publisher in names
        assert set(t.subscribers) <= names
        spec = next(p for p in PROCESSES if p.name == t.publisher)
        assert t.name in spec.publishes, f"{t.publisher} does not list {t.name}"


def test_rate_params_exist_in_config():
    cfg = PillarsConfig()
    for t in TOPICS.values():
        if not t.rate_param:
            continue
        node = cfg
        for part in t.rate_param.split("."):
            node = getattr(node, part)
        assert abs(1.0 / node - t.nominal_hz) < 1e-6, t.name


def test_frames_match_model_frames():
    from common.messages import Header
    allowed = set(Header.model_fields["frame"].annotation.__args__)
    assert {t.frame for t in TOPICS.values()} <= allowed
