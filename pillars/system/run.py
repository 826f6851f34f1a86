"""Orchestration of whole deployments: `pillars up` (until Ctrl-C) and `pillars run SCENARIO` (headless,
to the end of the scenario), both from the process table in pillars.system.processes."""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from common.clock import Clock
from common.config import PillarsConfig, dump_config, load_config
from common.runtime import install_stop_handlers
from common.topics import TOPICS
from common import messages as m
from pillars.system.access import OBSERVER, write_credentials
from pillars.system.artifacts import (BLOCKED_WINDOW, PATH_GAP_MAX, V_STILL, W_STILL, LoopCounters, RunSeries,
                                      RunSummary, Truth, TruthFileError, blocked_status, load_truth, run_outcome)
from pillars.system.launcher import Launcher, RestartSupervisor, free_port, free_port_block, wait_port
from pillars.system.record import read_recording
from pillars.system.processes import PROCESSES, enabled_processes, process
from services.loomo_sim.scenario import load_scenario

log = logging.getLogger("pillars.run")

STARTUP_TIMEOUT = 20.0
RECORDING_FILE = "run.mcap"                      # the run's one capture, in its run folder
DEFAULT_RECORD_KEYS = [n for n in TOPICS if n != "camera"]   # camera: 230 kB a frame, 5 Hz; --record-keys adds it
FINAL_STATS_WAIT = 2.0                           # s the recorder waits for the stopped processes' final @stats
# A run blocked this long (planner no_path and robot still, as seen live on the bus) is ended rather than left
# to duration_max: twice the BLOCKED_WINDOW the outcome needs, so the recording holds the whole window even if
# the live view and the recording differ by a message or two.
EARLY_STOP_AFTER = 2 * BLOCKED_WINDOW            # pipeline s
assert EARLY_STOP_AFTER > BLOCKED_WINDOW


class BlockedWatch:
    """Live view of the blocked condition from the bus (`path`, `safety` and `x_v`), for ending a blocked run early.

    blocked_for(now): pipeline seconds for which the planner has reported no_path without a break (messages at
    most PATH_GAP_MAX apart, the newest at most PATH_GAP_MAX old) while the estimated state said the robot
    stands still (|v| < V_STILL, |w| < W_STILL); 0 when not blocked; held_for(now) the same for the safety
    supervisor's decisions that say `held` (the lock-step app's ultrasonic stop holds the robot).  Only a hint to stop: the outcome is
    decided afterwards from the recording and truth.json (pillars.system.artifacts.run_outcome).

    moving_for(now): pipeline seconds for which every x_v said "moving" (for killing a process while the robot
    drives, whatever the start-up took)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._no_path_since: float | None = None     # stamp of the first no_path of the current unbroken run
        self._last_path: float | None = None         # stamp of the newest path message
        self._still_since: float | None = None       # stamp from which every x_v said "still"
        self._last_xv: float | None = None
        self._moving_since: float | None = None      # stamp from which every x_v said "not still"
        self._held_since: float | None = None        # stamp of the first `held` of the current unbroken run
        self._last_safety: float | None = None

    def on_path(self, msg: m.Path) -> None:
        t = msg.header.stamp
        with self._lock:
            if self._last_path is not None and t < self._last_path:
                return                               # out of order: the newer one decided already
            if blocked_status(msg) != "no_path":          # waiting for a walker is not blocked
                self._no_path_since = None
            elif self._no_path_since is None or t - self._last_path > PATH_GAP_MAX:
                self._no_path_since = t
            self._last_path = t

    def on_safety(self, msg: m.SafetyDecision) -> None:
        t = msg.header.stamp
        with self._lock:
            if self._last_safety is not None and t < self._last_safety:
                return
            if not msg.held:
                self._held_since = None
            elif self._held_since is None or t - self._last_safety > PATH_GAP_MAX:
                self._held_since = t
            self._last_safety = t

    def on_x_v(self, msg: m.XV) -> None:
        t = msg.header.stamp
        with self._lock:
            if self._last_xv is not None and t < self._last_xv:
                return
            still = msg.header.valid and abs(msg.v) < V_STILL and abs(msg.w) < W_STILL
            if not still:
                self._still_since = None
                if self._moving_since is None:
                    self._moving_since = t
            else:
                self._moving_since = None
                if self._still_since is None:
                    self._still_since = t
            self._last_xv = t

    def moving_for(self, now: float) -> float:
        with self._lock:
            if self._moving_since is None or now - self._last_xv > PATH_GAP_MAX:
                return 0.0
            return max(0.0, now - self._moving_since)

    def blocked_for(self, now: float) -> float:
        with self._lock:
            if self._no_path_since is None or self._still_since is None:
                return 0.0
            if now - self._last_path > PATH_GAP_MAX or now - self._last_xv > PATH_GAP_MAX:
                return 0.0                           # a silent planner or estimator is not "blocked"
            return max(0.0, now - max(self._no_path_since, self._still_since))

    def held_for(self, now: float) -> float:
        """As blocked_for, for the safety supervisor's decisions that say `held` (the app's ultrasonic stop)."""
        with self._lock:
            if self._held_since is None or self._still_since is None:
                return 0.0
            if now - self._last_safety > PATH_GAP_MAX or now - self._last_xv > PATH_GAP_MAX:
                return 0.0
            return max(0.0, now - max(self._held_since, self._still_since))


def _open_watch(cfg: PillarsConfig, clock: Clock, endpoint: str, credentials_dir: str | None = None):
    """(bus, BlockedWatch) subscribed to path and x_v; (None, None) if the bus cannot be opened (then the run
    ends by the goal or duration_max, as without the watch)."""
    from common.bus import Bus, open_client
    watch = BlockedWatch()
    try:
        bus = Bus(open_client(endpoint, OBSERVER, credentials_dir), cfg.namespace, "pillars_run", clock)
        bus.subscribe("path", watch.on_path)
        bus.subscribe("x_v", watch.on_x_v)
        bus.subscribe("safety", watch.on_safety)
    except Exception as e:          # the watch is an optimisation: the run goes on without it
        log.warning("no blocked watch (%s): a blocked run ends by duration_max", e)
        return None, None
    return bus, watch


@dataclass
class RunResult:
    """What run_scenario returns: the run's summary (written as summary.json) and what it was made from."""
    summary_data: RunSummary          # outcome, collisions, path length, duration, CPU shares, loop counters
    run_dir: Path
    png: Path | None = None
    killed: dict[str, float] = field(default_factory=dict)   # process -> pipeline time it was killed
    truth: Truth | None = None        # truth.json (None: the simulator left none, outcome "failed")
    series: RunSeries = field(default_factory=RunSeries, repr=False)   # what the pipeline published
    summary_file: Path | None = None

    # the summary's fields, read through (one statement of them: RunSummary)
    scenario = property(lambda self: self.summary_data.scenario)
    outcome = property(lambda self: self.summary_data.outcome)
    goal_reached = property(lambda self: self.summary_data.goal_reached)
    collisions = property(lambda self: self.summary_data.collisions)
    path_length = property(lambda self: self.summary_data.path_length)
    duration = property(lambda self: self.summary_data.duration)
    min_clearance = property(lambda self: self.summary_data.min_clearance)
    final_goal_distance = property(lambda self: self.summary_data.final_goal_distance)
    no_path_for = property(lambda self: self.summary_data.no_path_for)
    stopped_early = property(lambda self: self.summary_data.stopped_early)
    died = property(lambda self: self.summary_data.died)
    cpu = property(lambda self: self.summary_data.cpu_share)

    def summary(self) -> str:
        lines = [
            f"scenario       {self.scenario}",
            f"outcome        {self.outcome}",
            f"goal reached   {'yes' if self.goal_reached else 'no'}",
            f"collisions     {self.collisions}",
            f"min clearance  {'–' if self.min_clearance is None else f'{self.min_clearance:.2f} m'}",
            f"goal distance  {'–' if self.final_goal_distance is None else f'{self.final_goal_distance:.2f} m'}",
            f"path length    {self.path_length:.2f} m",
            f"duration       {self.duration:.1f} s",
        ]
        if self.no_path_for > 0:
            lines.append(f"no path for    {self.no_path_for:.1f} s at the end"
                         + (" (run ended early: blocked)" if self.stopped_early else ""))
        if self.summary_data.held_for > 0:
            lines.append(f"held           {self.summary_data.held_for:.1f} s at the end by the robot app's "
                         "ultrasonic stop" + (" (run ended early: blocked)" if self.stopped_early else ""))
        if self.cpu:
            lines.append("cpu share      " + ", ".join(f"{k} {v * 100:.0f}%" for k, v in self.cpu.items()))
        if self.died:
            lines.append("died early     " + ", ".join(self.died))
        if self.summary_data.restarts:
            lines.append("restarted      " + ", ".join(f"{k} ×{n}" for k, n in self.summary_data.restarts.items()))
        if self.png:
            lines.append(f"figure         {self.png}")
        return "\n".join(lines)


def _start_stack(launcher: Launcher, cfg: PillarsConfig, cfg_file: Path, sim_args: list[str] | None,
                 gateway_args: list[str], on_started=None, external: tuple[str, ...] = ()) -> None:
    """Router, then the robot (simulated or not), then gateway and pillars but those `external` (started by
    someone else: a pillar in another language, one under a debugger); waits for the listeners."""
    router_port = int(cfg.transport.router_listen.rsplit(":", 1)[1])
    host = cfg.transport.router_listen.split("/", 1)[1].rsplit(":", 1)[0]
    host = "127.0.0.1" if host in ("0.0.0.0", "[::]") else host
    r = launcher.start(process("router"), ["--config", str(cfg_file)])
    if not wait_port(host, router_port, STARTUP_TIMEOUT, r.alive):
        raise RuntimeError("the Zenoh router did not start:\n" + "\n".join(r.lines[-20:]))
    if sim_args is not None:
        s = launcher.start(process("loomo_sim"), sim_args)
        if not wait_port(cfg.robot.host, cfg.robot.base_port, STARTUP_TIMEOUT, s.alive):
            raise RuntimeError("the simulated Loomo did not start:\n" + "\n".join(s.lines[-20:]))
    if on_started:
        on_started()
    for spec in enabled_processes(cfg, with_sim=False):
        if spec.role == "router" or spec.name in external:
            continue
        extra = gateway_args if spec.role == "gateway" else []
        launcher.start(spec, ["--config", str(cfg_file), *extra])


def session_env(session_dir: Path) -> dict[str, str]:
    """What every process of one `pillars run` / `pillars up` session gets: a folder for what a pillar keeps across
    its own restart (estimation's world frame), and a fresh set of Zenoh credentials (pillars.system.access),
    both in the session's folder."""
    session_dir = Path(session_dir).resolve()      # absolute: printed for tools run from anywhere
    creds = session_dir / "credentials"
    write_credentials(creds, overwrite=True)
    return {"PILLARS_STATE_DIR": str(session_dir / "state"), "PILLARS_CREDENTIALS": str(creds)}


def check_external(external) -> tuple[str, ...]:
    """Names of gateway or pillar processes (the ones another program may stand in for)."""
    names = {p.name for p in PROCESSES if p.role in ("gateway", "pillar")}
    bad = [n for n in external if n not in names]
    if bad:
        raise ValueError(f"--external {', '.join(bad)}: not a gateway or pillar; one of {', '.join(sorted(names))}")
    return tuple(external)


def external_help(cfg: PillarsConfig, cfg_file: Path, env: dict[str, str], external: tuple[str, ...]) -> str:
    """How to start the processes left out: the configuration, the router, the credentials."""
    creds = env.get("PILLARS_CREDENTIALS", "")
    return "\n".join(
        f"pillars: {name} is external: start it with --config {cfg_file} (router {cfg.transport.connect}, Zenoh "
        f"user/password from {creds}/{name}.cred; docs/wire-format.md), e.g. "
        f"PILLARS_CREDENTIALS={creds} python -m {process(name).module} --config {cfg_file}" for name in external)


def up(config_path: str | None = None, robot_host: str | None = None, scenario: str = "static_objects",
       log_dir: Path | None = None, restart: str = "unless-stopped", external: tuple[str, ...] = ()) -> int:
    """Run the whole stack until Ctrl-C / SIGTERM: on the simulated Loomo, or on a real one (robot_host); a
    process that exits is started again by `restart` policy (RestartSupervisor, as compose.yaml's).  external:
    processes not started (someone else runs them against this stack's configuration file and router)."""
    external = check_external(external)
    if robot_host:
        cfg = load_config(config_path)
    else:
        scn = load_scenario(scenario)
        cfg = scn.pipeline_config(config_path)
    log_dir = log_dir or Path("runs") / f"up-{time.strftime('%Y%m%d-%H%M%S')}"
    log_dir.mkdir(parents=True, exist_ok=True)
    cfg_file = log_dir / "config.yaml"
    cfg_file.write_text(dump_config(cfg))
    launcher = Launcher(log_dir / "logs", env=session_env(log_dir))
    stop = threading.Event()
    install_stop_handlers(stop, grace=None)     # the launcher stops (and if need be kills) its children itself
    sim_args = None if robot_host else ["--scenario", scenario,
                                        "--config", str(cfg_file), "--out", str(log_dir), "--endless"]
    gw = ["--robot", robot_host] if robot_host else []
    try:
        _start_stack(launcher, cfg, cfg_file, sim_args, gw, external=external)
        if external:
            print(external_help(cfg, cfg_file, launcher.env, external), flush=True)
        print(f"pillars up: {len(launcher.children)} processes, logs in {log_dir}; Ctrl-C stops everything\n"
              f"pillars up: for pillars topics / echo / hz / record: export PILLARS_CREDENTIALS="
              f"{launcher.env['PILLARS_CREDENTIALS']} PILLARS_ROUTER={cfg.transport.connect}", flush=True)
        supervisor = RestartSupervisor(launcher, restart, never=("tool",), log=log)
        while not stop.wait(0.5):
            for name in supervisor.poll():
                print(f"pillars up: process {name} restarted ({supervisor.restarts[name]} so far)", flush=True)
            for c in launcher.dead():
                if not getattr(c, "_reported", False) and not supervisor.pending(c.name):
                    c._reported = True
                    print(f"pillars up: process {c.name} exited with code {c.proc.returncode} "
                          f"(restart policy {restart}: not restarted)", flush=True)
    finally:
        launcher.stop_all()
    return 0


def run_scenario(scenario_path: str, out_dir: Path | None = None, rate: float = 1.0,
                 config_path: str | None = None, echo: bool = False, overrides: dict | None = None,
                 figure: Callable[..., Path] | None = None, kill_after: dict[str, float] | None = None,
                 scenario_overrides: dict | None = None, record: Path | str | None = None,
                 record_keys: list[str] | None = None, stop_when_blocked: bool = True,
                 kill_after_moving: dict[str, float] | None = None, restart: str = "on-failure",
                 side_processes: list | None = None, external: tuple[str, ...] = ()) -> RunResult:
    """Run one scenario headless through every process and return its outcome (RunSummary: from truth.json and
    the recording, pillars.system.artifacts.run_outcome).

    kill_after: {process name: pipeline seconds} kills that process mid-run (robustness tests).
    kill_after_moving: {process name: pipeline seconds} kills it once the robot has moved (x_v) that long
    without a pause: a kill while driving, however long the start-up took on a loaded machine.
    scenario_overrides: merged into the scenario (e.g. {"duration_max": 20}); the run folder keeps the
    scenario exactly as run, so the run can be repeated.
    figure: draws the run figure, figure(png, truth, series, work_area, title, duration=, outcome=) -> png (`pillars run`
    passes pillars.study.figures.plot_run; the system floor draws nothing itself); None: no figure.
    Every run is captured once, by the recorder process (pillars.system.record), from before the pillars start
    to after they stopped: record (default RUN_DIR/run.mcap) is the MCAP file, record_keys the Table 1 names
    (default all but camera); the processes' final @stats go into it too.  The figure, RunResult.series and
    summary.json's loops are read from that recording.
    side_processes: [(ProcessSpec of role "tool", argv)] started with the session's environment once the stack
    is up (a flooder, a probe, a pillar's stand-in: `{config}` in argv is the run's configuration file); never
    restarted, and one that ends is not a death.
    external: gateway or pillar processes not started (a side process, or someone else, stands in for them).
    restart: the policy for a gateway or pillar that exits mid-run (RestartSupervisor; the simulator and the
    recorder are never restarted); each restart is logged and counted in the summary's `restarts`.
    stop_when_blocked: end the run once the planner has said no_path with the robot still for EARLY_STOP_AFTER s
    (seen live on the bus, BlockedWatch) by stopping the simulator (its truth.json then says "interrupted");
    the run still ends by duration_max if the watch cannot be opened."""
    external = check_external(external)
    import yaml

    from common.config import deep_merge
    from services.loomo_sim.scenario import Scenario

    scn = load_scenario(scenario_path)
    if scenario_overrides:
        scn = Scenario.model_validate(deep_merge(scn.model_dump(mode="json"), scenario_overrides))
    out_dir = Path(out_dir or Path("runs") / f"{scn.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    out_dir.mkdir(parents=True, exist_ok=True)
    scenario_file = out_dir / "scenario.yaml"
    scenario_file.write_text(yaml.safe_dump(scn.model_dump(mode="json"), sort_keys=False))
    port, base = free_port(), free_port_block(6)
    endpoint = f"tcp/127.0.0.1:{port}"
    extra = {"transport": {"router_listen": endpoint, "connect": endpoint},
             "robot": {"host": "127.0.0.1", "base_port": base},
             "clock": {"rate": rate, "epoch": time.time()}}
    cfg = scn.pipeline_config(config_path, deep_merge(overrides or {}, extra))
    cfg_file = out_dir / "config.yaml"
    cfg_file.write_text(dump_config(cfg))
    clock = Clock.from_config(cfg.clock)
    launcher = Launcher(out_dir / "logs", echo=echo, env=session_env(out_dir))
    rec_path = Path(record) if record else out_dir / RECORDING_FILE
    cpu: dict[str, tuple[float, float]] = {}
    died: list[str] = []
    killed: dict[str, float] = {}
    watch_bus, watch, stopped_early = None, None, False
    supervisor = RestartSupervisor(launcher, restart, log=log)
    side_names = {spec.name for spec, _ in side_processes or ()}
    if any(spec.role != "tool" for spec, _ in side_processes or ()):
        raise ValueError("side processes are tools (role 'tool'): never restarted")

    def start_recorder():   # its own process: arrival times not delayed by this one's work
        from pillars.system.processes import ProcessSpec
        from pillars.system.record import READY_LINE
        rec = launcher.start(ProcessSpec("recorder", "pillars.system.record", "tool"),
                             ["--config", str(cfg_file), "--final-stats-wait", str(FINAL_STATS_WAIT),
                              str(rec_path), *(record_keys or DEFAULT_RECORD_KEYS)])
        deadline = time.monotonic() + STARTUP_TIMEOUT
        while not any(READY_LINE in ln for ln in rec.lines) and rec.alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        if not any(READY_LINE in ln for ln in rec.lines):
            raise RuntimeError("the recorder did not start:\n" + "\n".join(rec.lines[-20:]))
        for spec, argv in side_processes or ():
            launcher.start(spec, [str(cfg_file) if a == "{config}" else a for a in argv])

    try:
        _start_stack(launcher, cfg, cfg_file,
                     ["--scenario", str(scenario_file), "--config", str(cfg_file), "--out", str(out_dir)], [],
                     on_started=start_recorder, external=external)
        sim = launcher.children["loomo_sim"]
        t_start = clock.now()
        wall_limit = time.monotonic() + (scn.duration_max + 30.0) / rate + STARTUP_TIMEOUT
        if stop_when_blocked or kill_after_moving:
            watch_bus, watch = _open_watch(cfg, clock, endpoint, launcher.env["PILLARS_CREDENTIALS"])
            if kill_after_moving and watch is None:
                raise RuntimeError("kill_after_moving needs the bus watch, which could not be opened")
        while sim.alive() and time.monotonic() < wall_limit:
            time.sleep(0.25)
            cpu.update(launcher.cpu_report())
            if stop_when_blocked and watch is not None and max(watch.blocked_for(clock.now()),
                                                               watch.held_for(clock.now())) >= EARLY_STOP_AFTER:
                log.warning("blocked for %.0f s (no path, or held by the app's ultrasonic stop; robot still): ending "
                            "the run", EARLY_STOP_AFTER)
                stopped_early = True
                launcher.stop("loomo_sim")      # SIGTERM: the simulator writes truth.json and exits
                break
            due = [n for n, after in (kill_after or {}).items() if clock.now() - t_start >= after]
            due += [n for n, after in (kill_after_moving or {}).items() if watch.moving_for(clock.now()) >= after]
            for name in due:
                if name not in killed:
                    killed[name] = clock.now()
                    c = launcher.children.get(name)
                    if c:
                        c.proc.kill()
            supervisor.poll()
            for c in launcher.dead():
                if supervisor.pending(c.name) or (c.spec is not None and supervisor.wants(c)):
                    continue
                if (c.name != "loomo_sim" and c.name not in died and c.name not in killed
                        and c.name not in side_names):
                    died.append(c.name)
                    log.error("process %s exited early (code %s):\n%s", c.name, c.proc.returncode,
                              "\n".join(c.lines[-15:]))
        if sim.alive():
            log.error("the simulated Loomo did not finish in time; stopping it")
            launcher.stop("loomo_sim")
    finally:
        if watch_bus is not None:
            try:
                watch_bus.close()
            except Exception as e:
                log.warning("closing the blocked watch's session: %s", e)
        # the pillars and the gateway first: each publishes its final @stats before its session closes; then
        # the recorder (it waits for those, then writes the summary section and closes the file); the router last
        launcher.stop_all(order=[n for n in reversed(list(launcher.children)) if n not in ("router", "recorder")])
        launcher.stop("recorder", timeout=30.0)
        launcher.stop_all()
    series, loops = RunSeries(), {}
    if rec_path.exists():
        recording = read_recording(rec_path)
        series = RunSeries.from_recording(recording)
        loops = loops_from_stats(recording.stats)
    else:
        log.error("%s: the run's recording is missing", rec_path)
    try:
        truth: Truth | None = load_truth(out_dir)
    except TruthFileError as e:
        log.error("%s", e)
        truth = None
    facts = run_outcome(truth, series)
    # Duration counts from the first motion command: start-up of the processes is not driving time.
    duration = truth.driving_time() if truth else 0.0
    summary = RunSummary(
        scenario=scn.name, outcome=facts.outcome, goal_reached=facts.goal_reached, collisions=facts.collisions,
        path_length=truth.path_length if truth else 0.0, duration=duration, min_clearance=facts.min_clearance,
        final_goal_distance=facts.final_goal_distance, no_path_for=facts.no_path_for, held_for=facts.held_for,
        stopped_early=stopped_early,
        cpu_share={k: c / max(w, 1e-9) for k, (c, w) in cpu.items()}, died=died, restarts=dict(supervisor.restarts),
        clock_rate=rate, loops=loops,
        recording=str(rec_path.relative_to(out_dir) if rec_path.is_relative_to(out_dir) else rec_path.resolve()))
    result = RunResult(summary, out_dir, killed=killed, truth=truth, series=series)
    if figure and truth:
        result.png = figure(out_dir / "run.png", truth, series, cfg.planning.work_area, scn.name,
                            duration=result.duration, outcome=summary.outcome)
    result.summary_file = summary.write(out_dir)
    return result


def loops_from_stats(stats: dict[str, dict]) -> dict[str, dict[str, LoopCounters]]:
    """@stats bodies (process -> body) -> process -> loop -> counters (RunSummary.loops)."""
    return {proc: {lp["name"]: LoopCounters.model_validate(lp) for lp in body.get("loops", [])}
            for proc, body in sorted(stats.items())}
