"""Reading the project's own torch weights files (the CNN detector's, the trajectory model's): one format check and
one error, which names the file and the command that makes it."""
from __future__ import annotations

from pathlib import Path


class WeightsError(RuntimeError):
    """A weights file is missing, unreadable, of another format, or does not fit its network."""


def read_weights(path: Path, what: str, fmt: str, train_cmd: str) -> dict:
    """The file's dict (torch.load, weights only, on the CPU) after checking its `format` tag is `fmt`; WeightsError
    naming `what`, the file and `train_cmd` otherwise."""
    if not path.is_file():
        raise WeightsError(f"{what} weights not found: {path} (train them with `{train_cmd}`)")
    import torch                  # only the processes that load a network pay for torch
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:        # noqa: BLE001 - any unreadable file is the same error for the user
        raise WeightsError(f"{what} weights {path} cannot be read: {e}") from e
    if not isinstance(blob, dict) or blob.get("format") != fmt:
        got = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise WeightsError(f"{what} weights {path} are not a {fmt} file (format {got!r})")
    return blob
