"""ETH/UCY pedestrian trajectories (the Social-GAN splits) and the standard protocol's windows.

The files live outside the repository, in ../shared/data/ethucy_sgan/ (SOURCES.md there: origin, licences,
format, protocol); they are read from there and never copied.  One observation a line, tab-separated
`frame ped_id x y`, x and y in metres (world frame), frames 10 apart = 0.4 s (2.5 Hz).

A window is the protocol's unit: a pedestrian present in 20 consecutive frames (8 observed, 3.2 s, then 12 to
predict, 4.8 s), every start frame (stride 1), as Social GAN counts them.  With each window come its neighbours:
the other pedestrians present at the last observed frame and the one before (their positions and velocities
then), which the social model reads.

    scene_files(split, scene)   # the files of one leave-one-scene-out split: "train", "val" or "test"
    load_windows(paths)         # -> Windows (obs, fut, neighbours) over those files
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
DATA_DIR = ROOT.parent / "shared" / "data" / "ethucy_sgan"


def _cloned_from_data_dir() -> Path | None:
    """The same folder beside the checkout this one was cloned from, for a local clone made elsewhere (a test of
    a fresh clone in a temporary folder: `git clone . /tmp/x`); None where there is none."""
    import subprocess
    try:
        url = subprocess.run(["git", "-C", str(ROOT), "config", "--get", "remote.origin.url"], capture_output=True,
                             text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    origin = Path(url[len("file://"):] if url.startswith("file://") else url)
    if not url or not origin.is_absolute() or not origin.is_dir():
        return None
    return origin.resolve().parent / "shared" / "data" / "ethucy_sgan"

DT = 0.4               # seconds between two protocol steps (frame step 10 at 25 fps)
FRAME_STEP = 10
OBS_LEN = 8            # observed steps (3.2 s)
PRED_LEN = 12          # predicted steps (4.8 s)
SEQ_LEN = OBS_LEN + PRED_LEN

SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
# file stems in all_data/ (train/ and val/ add _train, _val)
STEMS = ("biwi_eth", "biwi_hotel", "crowds_zara01", "crowds_zara02", "crowds_zara03", "students001",
         "students003", "uni_examples")
TEST_STEMS = {"eth": ("biwi_eth",), "hotel": ("biwi_hotel",), "univ": ("students001", "students003"),
              "zara1": ("crowds_zara01",), "zara2": ("crowds_zara02",)}

MAX_NEIGHBOURS = 8     # neighbours kept per window, nearest first (more are rare within NEIGHBOUR_RANGE)
NEIGHBOUR_RANGE = 6.0  # [m] beyond this a pedestrian is not a neighbour


class DataMissing(FileNotFoundError):
    """The ETH/UCY folder (or one of its files) is not where SOURCES.md says it is."""


def data_dir(path: Path | str | None = None) -> Path:
    d = Path(path) if path else DATA_DIR
    if path is None and not (d / "all_data").is_dir():
        d = _cloned_from_data_dir() or d
    if not (d / "all_data").is_dir():
        raise DataMissing(f"ETH/UCY data not found: {d}/all_data is missing (expected the Social-GAN splits "
                          f"in ../shared/data/ethucy_sgan/ beside the project root; see its SOURCES.md)")
    return d


def scene_files(split: str, scene: str, root: Path | str | None = None) -> list[Path]:
    """Files of one leave-one-scene-out split (SOURCES.md): test = the scene's all_data files; train / val =
    every other scene's train/ or val/ files (univ's split also leaves out both students files)."""
    if scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; one of {SCENES}")
    d = data_dir(root)
    if split == "test":
        paths = [d / "all_data" / f"{s}.txt" for s in TEST_STEMS[scene]]
    elif split in ("train", "val"):
        paths = [d / split / f"{s}_{split}.txt" for s in STEMS if s not in TEST_STEMS[scene]]
    else:
        raise ValueError(f"split must be train, val or test, not {split!r}")
    for p in paths:
        if not p.is_file():
            raise DataMissing(f"ETH/UCY file missing: {p}")
    return paths


def read_file(path: Path | str) -> np.ndarray:
    """(N, 4) float array: frame index (frame / 10), ped id, x, y; a malformed file raises naming the path."""
    try:
        a = np.loadtxt(path, dtype=float, ndmin=2)
    except (OSError, ValueError) as e:
        raise ValueError(f"cannot read ETH/UCY file {path}: {e}") from e
    if a.shape[1] != 4:
        raise ValueError(f"ETH/UCY file {path}: {a.shape[1]} columns, expected 4 (frame ped_id x y)")
    a = a.copy()
    a[:, 0] = np.round(a[:, 0] / FRAME_STEP)
    return a


def sha256(path: Path | str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@dataclass
class Windows:
    """Protocol windows of a set of files, all in metres, world frame.
    obs (N, 8, 2), fut (N, 12, 2); nb_pos / nb_vel (N, MAX_NEIGHBOURS, 2): the neighbours' positions at the
    last observed frame and their velocities over the step before [m/s] (zeros where nb_mask is False)."""
    obs: np.ndarray
    fut: np.ndarray
    nb_pos: np.ndarray
    nb_vel: np.ndarray
    nb_mask: np.ndarray
    source: np.ndarray          # (N,) index into `files`
    files: list[str]

    def __len__(self) -> int:
        return len(self.obs)

    def subset(self, idx) -> "Windows":
        return Windows(self.obs[idx], self.fut[idx], self.nb_pos[idx], self.nb_vel[idx], self.nb_mask[idx],
                       self.source[idx], self.files)


def windows_of(a: np.ndarray, max_neighbours: int = MAX_NEIGHBOURS) -> tuple[np.ndarray, ...]:
    """The protocol windows of one file's observations `a` (read_file's array).  Steps are the file's
    consecutive frames (its sorted distinct frame numbers), as Social GAN's loader counts them: a pedestrian
    counts when present in 20 consecutive ones, also across the few frame-number gaps of the ETH files (the
    constant-velocity figures of SOURCES.md are measured that way), and only in a window of 20 steps in which
    another pedestrian is present throughout too (Social GAN's min_ped: "more than one pedestrian considered";
    measured: without it eth's constant velocity is 1.08/2.28 m over 364 windows, with it 1.00/2.23 over 181,
    the published figure)."""
    uniq = np.unique(a[:, 0])
    step = np.searchsorted(uniq, a[:, 0])             # frame number -> step index
    pids = a[:, 1].astype(np.int64)
    n_steps = len(uniq)
    # per step: the pedestrians present, their positions, and their velocity over the step before (NaN: absent)
    order = np.lexsort((pids, step))
    step, pids, xy = step[order], pids[order], a[order, 2:4]
    bounds = np.searchsorted(step, np.arange(n_steps + 1))
    vel = np.full_like(xy, np.nan)
    for k in range(1, n_steps):
        lo, hi = bounds[k], bounds[k + 1]
        plo, phi = bounds[k - 1], bounds[k]
        prev_ids = pids[plo:phi]
        j = np.searchsorted(prev_ids, pids[lo:hi])
        j = np.minimum(j, max(len(prev_ids) - 1, 0))
        ok = (len(prev_ids) > 0) & (prev_ids[j] == pids[lo:hi]) if len(prev_ids) else np.zeros(hi - lo, bool)
        vel[lo:hi][ok] = (xy[lo:hi][ok] - xy[plo:phi][j[ok]]) / DT
    obs, fut, nbp, nbv, nbm, starts = [], [], [], [], [], []
    for pid in np.unique(pids):
        sel = np.flatnonzero(pids == pid)             # sorted by step
        st = step[sel]
        track = xy[sel]
        for s in range(len(st) - SEQ_LEN + 1):
            if st[s + SEQ_LEN - 1] - st[s] != SEQ_LEN - 1:
                continue
            w = track[s:s + SEQ_LEN]
            k = st[s + OBS_LEN - 1]
            lo, hi = bounds[k], bounds[k + 1]
            others = (pids[lo:hi] != pid) & ~np.isnan(vel[lo:hi, 0])
            P, V = xy[lo:hi][others], vel[lo:hi][others]
            d = np.hypot(*(P - w[OBS_LEN - 1]).T)
            near = np.flatnonzero(d <= NEIGHBOUR_RANGE)
            near = near[np.argsort(d[near], kind="stable")][:max_neighbours]
            Pk = np.zeros((max_neighbours, 2))
            Vk = np.zeros((max_neighbours, 2))
            Mk = np.zeros(max_neighbours, dtype=bool)
            Pk[:len(near)], Vk[:len(near)], Mk[:len(near)] = P[near], V[near], True
            obs.append(w[:OBS_LEN])
            fut.append(w[OBS_LEN:])
            nbp.append(Pk)
            nbv.append(Vk)
            nbm.append(Mk)
            starts.append(st[s])
    u, c = np.unique(starts, return_counts=True)
    keep = np.isin(starts, u[c > 1])
    if not keep.any():
        z = np.zeros((0, max_neighbours, 2))
        return (np.zeros((0, OBS_LEN, 2)), np.zeros((0, PRED_LEN, 2)), z, z.copy(),
                np.zeros((0, max_neighbours), dtype=bool))
    return tuple(np.array(x)[keep] for x in (obs, fut, nbp, nbv, nbm))


def load_windows(paths, max_neighbours: int = MAX_NEIGHBOURS) -> Windows:
    parts = []
    for i, p in enumerate(paths):
        o, f, P, V, M = windows_of(read_file(p), max_neighbours)
        parts.append((o, f, P, V, M, np.full(len(o), i)))
    cat = [np.concatenate([pt[k] for pt in parts]) for k in range(6)]
    return Windows(*cat[:5], source=cat[5].astype(np.int64), files=[str(p) for p in paths])
