"""One valid example message per Table 1 topic (used by the contract tests)."""
from common import messages as m
from common.topics import TOPICS


def header(frame: str, stamp: float = 100.0, seq: int = 3) -> m.Header:
    return m.Header(stamp=stamp, seq=seq, source="test", frame=frame, inputs={"x_v": stamp - 0.05})


def sample(name: str) -> m.Message:
    t = TOPICS[name]
    h = header(t.frame)
    if name == "camera":
        return m.Camera(header=h, width=4, height=2, encoding="bgr8", data=bytes(range(24)))
    if name == "bboxes":
        return m.BBoxes(header=h, image_width=320, image_height=240, image_stamp=99.9,
                        boxes=[m.BBox(cx=100, cy=120, w=20, h=40, score=0.9)])
    if name == "p_obj":
        return m.PObj(header=h, objects=[m.ObjectPosition(x=1.5, y=-0.2),
                                         m.ObjectPosition(x=2.0, y=-1.7, label="person", cut=True, edge_y=-1.5)])
    if name == "x_imu":
        return m.XImu(header=h, x=2.0, y=-1.5, theta=0.6, v=0.25, w=0.01)
    if name == "x_v":
        return m.XV(header=h, x=0.3, y=0.1, theta=0.2, v=0.25, w=0.0)
    if name == "map_obj":
        return m.MapObj(header=h, objects=[m.MappedObject(id=1, x=0.9, y=0.3, first_seen=90, last_seen=99, n_obs=12)])
    if name == "t_obj":
        return m.TObj(header=h, trajectories=[m.Trajectory(id=1, label="person", vx=0.25, vy=0.0, points=[
            m.TrajPoint(x=1.0, y=0.2, t=0.0), m.TrajPoint(x=1.25, y=0.2, t=1.0)])])
    if name == "path":
        return m.Path(header=h, status="rrt", goal_x=3.0, goal_y=1.0,
                      points=[m.PathPoint(x=0.0, y=0.0, theta=0.3, v=0.25, t=0.0),
                              m.PathPoint(x=0.06, y=0.02, theta=0.3, v=0.25, t=0.25)],
                      obstacles=[m.Obstacle(x=0.9, y=0.3, radius=0.5)], plan_time=0.02, iterations=700)
    if name == "control_cmds":
        return m.ControlCmds(header=h, v=0.2, w=-0.1, status="ok", solver_status="Solve_Succeeded",
                             solve_time=0.0004, path_seq=7, predicted=[m.PredictedState(x=0, y=0, theta=0)])
    if name == "safety":
        return m.SafetyDecision(header=h, action="slow", v=0.25, w=0.05, cmd_v=0.5, cmd_w=0.1, clearance=0.07,
                                object_id=3, stop_distance=0.31, reason="object 3: 0.02 m from the footprint")
    raise KeyError(name)
