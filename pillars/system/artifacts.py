"""Typed models of what a `pillars run` leaves in its run folder, and their readers.

* truth.json: the simulator's ground truth, `services.loomo_sim.truth.Truth` (read with `load_truth`);
* summary.json: `RunSummary` (written by pillars.system.run);
* run.mcap (pillars.system.record; the one capture of a run): `RunSeries`, the decoded Table 1 messages the
  figures and the experiment metrics use (`load_series`), and the processes' final loop counters.

A reader that meets a missing or malformed file raises `RunFileError` naming the file.
"""
from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from common import messages as m
from common.topics import TOPICS
from services.loomo_sim.truth import Truth, TruthFileError, load_truth

__all__ = ["LoopCounters", "RunFileError", "RunSeries", "RunSummary", "Truth", "TruthFileError", "load_series",
           "load_summary", "load_truth"]

SUMMARY_FILE = "summary.json"


class RunFileError(ValueError):
    """A run file is missing or malformed; the message names the file."""


class LoopCounters(BaseModel):
    """One Rate loop's counters at the end of the run (its process's final @stats, common.clock.LoopStats)."""
    model_config = ConfigDict(extra="ignore")
    dt: float
    ticks: int
    overruns: int
    worst_lag: float


class RunSummary(BaseModel):
    """summary.json: the outcome of one run as `pillars run` prints it, plus what each process measured."""
    model_config = ConfigDict(extra="forbid")
    scenario: str
    outcome: str                       # goal_reached | timeout | interrupted | failed
    goal_reached: bool
    collisions: int
    path_length: float
    duration: float                    # pipeline seconds from the first motion command to the end
    cpu_share: dict[str, float] = Field(default_factory=dict)     # process -> share of one core
    died: list[str] = Field(default_factory=list)
    clock_rate: float = 1.0
    loops: dict[str, dict[str, LoopCounters]] = Field(default_factory=dict)   # process -> loop -> counters
    recording: str = ""                # the run's MCAP capture, relative to the run folder if inside it

    def write(self, run_dir: Path) -> Path:
        path = Path(run_dir) / SUMMARY_FILE
        path.write_text(self.model_dump_json(indent=2))
        return path


def load_summary(run_dir: str | Path) -> RunSummary:
    path = Path(run_dir)
    if path.is_dir():
        path = path / SUMMARY_FILE
    try:
        return RunSummary.model_validate_json(path.read_text())
    except OSError as e:
        raise RunFileError(f"{path}: cannot read the run summary ({e.strerror})") from None
    except ValidationError as e:
        raise RunFileError(f"{path}: not a valid summary.json: {e}") from None


SERIES_TOPICS = ("x_v", "path", "control_cmds", "map_obj", "t_obj", "p_obj")


class RunSeries(BaseModel):
    """What the pipeline published during a run, decoded: the Table 1 messages the figures and the metrics
    read, each list in arrival order."""
    model_config = ConfigDict(extra="forbid")
    x_v: list[m.XV] = Field(default_factory=list)
    path: list[m.Path] = Field(default_factory=list)
    control_cmds: list[m.ControlCmds] = Field(default_factory=list)
    map_obj: list[m.MapObj] = Field(default_factory=list)
    t_obj: list[m.TObj] = Field(default_factory=list)
    p_obj: list[m.PObj] = Field(default_factory=list)

    @classmethod
    def from_messages(cls, messages: dict[str, list[m.Message]]) -> "RunSeries":
        return cls(**{k: list(messages.get(k, [])) for k in SERIES_TOPICS})

    @classmethod
    def from_recording(cls, rec) -> "RunSeries":
        """Decode the series keys of a pillars.system.record.Recording (keys it lacks stay empty); a payload that
        does not decode is left out, as a consumer on the bus would drop it."""
        out: dict[str, list[m.Message]] = {k: [] for k in SERIES_TOPICS}
        for r in rec.messages:
            if r.name in out:
                try:
                    out[r.name].append(m.decode(r.data, TOPICS[r.name].model))
                except m.DecodeError:
                    pass
        return cls(**out)


def load_series(run_dir: str | Path) -> RunSeries:
    """The series of the run in `run_dir`, decoded from its recording (summary.json's `recording`)."""
    run_dir = Path(run_dir)
    rec = Path(load_summary(run_dir).recording or "run.mcap")
    path = rec if rec.is_absolute() else run_dir / rec
    if not path.exists():
        raise RunFileError(f"{path}: the run's recording is missing")
    from pillars.system.record import read_recording
    return RunSeries.from_recording(read_recording(path))
