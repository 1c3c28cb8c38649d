"""Atomic checkpoints: written to a temporary file in the same folder, then renamed over the
old one, so a kill at any moment leaves the previous checkpoint or the new one, never half.

A checkpoint (``checkpoint.pt``) or a trained policy (``policy.pt``) is what users share, so it
holds tensors and plain data only and is read with ``torch.load(weights_only=True)``: a file
that asks to build any other object (and so could run code while it loads) is refused.
Numpy values are stored as tensors or plain numbers under a tag and come back as numpy:
an ``np.ndarray`` (e.g. an RNG key or a replay buffer) as a tensor, a numpy scalar as a Python
number with its dtype's name. Everything else must be a tensor, ``int``, ``float``, ``bool``,
``str``, ``bytes``, ``None`` or a dict, list or tuple of those; anything else is refused when
the checkpoint is saved (not when someone tries to resume from it).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import re
import tempfile
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mfg.runs.config import UserInputError
from mfg.runs.results import file_mode

_ARRAY = "__numpy_ndarray__"  # {_ARRAY: tensor}
_SCALAR = "__numpy_scalar__"  # {_SCALAR: dtype name, "value": Python number}
_PLAIN = (int, float, bool, str, bytes, type(None))


def encode(obj: Any, where: str = "state") -> Any:
    """``obj`` as tensors and plain data only (numpy arrays and scalars tagged)."""
    if isinstance(obj, torch.Tensor) or isinstance(obj, _PLAIN):
        return obj
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError(f"{where}: a numpy array of Python objects cannot be checkpointed")
        return {_ARRAY: torch.from_numpy(np.array(obj, copy=True, order="C"))}
    if isinstance(obj, np.generic):
        return {_SCALAR: obj.dtype.str, "value": obj.item()}
    if isinstance(obj, dict):
        out = OrderedDict() if isinstance(obj, OrderedDict) else {}
        for k, v in obj.items():
            if not isinstance(k, _PLAIN):
                raise TypeError(f"{where}: key {k!r} is not plain data")
            out[k] = encode(v, f"{where}[{k!r}]")
        if isinstance(out, OrderedDict) and hasattr(obj, "_metadata"):  # nn.Module versions
            out._metadata = encode(obj._metadata, where)  # type: ignore[attr-defined]
        return out
    if isinstance(obj, (list, tuple)):
        items = [encode(v, f"{where}[{i}]") for i, v in enumerate(obj)]
        return items if isinstance(obj, list) else tuple(items)
    raise TypeError(f"{where}: a {type(obj).__name__} cannot be checkpointed (tensors, numpy"
                    " arrays and plain data only)")


def decode(obj: Any) -> Any:
    """The inverse of :func:`encode`."""
    if isinstance(obj, dict):
        if set(obj) == {_ARRAY} and isinstance(obj[_ARRAY], torch.Tensor):
            return obj[_ARRAY].numpy()
        if set(obj) == {_SCALAR, "value"}:
            return np.dtype(obj[_SCALAR]).type(obj["value"])
        out = OrderedDict() if isinstance(obj, OrderedDict) else {}
        for k, v in obj.items():
            out[k] = decode(v)
        if isinstance(out, OrderedDict) and hasattr(obj, "_metadata"):
            out._metadata = obj._metadata  # type: ignore[attr-defined]
        return out
    if isinstance(obj, list):
        return [decode(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(decode(v) for v in obj)
    return obj


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` (tensors and plain data only) to ``path`` atomically: a temporary file in the
    same folder, then renamed over the old one."""
    data = encode(state)  # before any file is touched: a bad state is the caller's bug
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, file_mode())  # the umask's mode, not mkstemp's 0600
        with os.fdopen(fd, "wb") as fh:
            torch.save(data, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def load_checkpoint(path: Path, keys: tuple[str, ...] = ()) -> dict[str, Any]:
    """Read a checkpoint or policy file (tensors and plain data only); a missing, truncated,
    foreign or unsafe file, or one without ``keys``, is one line, exit 2."""
    if not path.is_file():
        raise UserInputError(f"checkpoint {str(path)!r} does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"GLOBAL (\S+)", str(exc))
        what = f"it asks for {found.group(1)}" if found else " ".join(str(exc).split())[:200]
        raise UserInputError(f"checkpoint {str(path)!r} is refused: it holds more than tensors"
                             f" and plain data, and loading it could run code ({what})"
                             ) from None
    except Exception as exc:  # a truncated or foreign file
        msg = " ".join(str(exc).split())
        raise UserInputError(f"checkpoint {str(path)!r} cannot be read: {msg}") from None
    try:
        data = decode(data)
    except (TypeError, ValueError) as exc:  # e.g. a numpy tag naming no dtype
        msg = " ".join(str(exc).split())[:200]
        raise UserInputError(f"checkpoint {str(path)!r} cannot be read: {msg}") from None
    missing = [k for k in keys if not isinstance(data, dict) or k not in data]
    if not isinstance(data, dict) or missing:
        raise UserInputError(f"checkpoint {str(path)!r} is not one of ours: it lacks"
                             f" {', '.join(missing) or 'a table of settings'}")
    return data
