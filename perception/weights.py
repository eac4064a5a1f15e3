"""The detector weights file: one file holding a header and the tensors.

Layout: ``torch.save`` of a dict::

    {"magic": "scmp-sim-detector-weights", "format_version": 1,
     "header": {"config": DetectorConfig JSON, "class_names": [...], "metadata": {...},
                "sha256": hex digest of the tensor payload, "tensors": count},
     "state_dict": {name: tensor},          # the weights to deploy (the EMA weights in training)
     "train_state": {...}}                  # optional: what resuming training needs

The payload digest covers every tensor of ``state_dict`` in key order: its name, dtype, shape and
raw bytes. Loading uses ``torch.load(weights_only=True)`` (no code runs from a file) and checks,
in order: readable, magic, version, header fields, config, class names, digest, and that the
tensors' names and shapes are the ones the config's architecture has. Any failure raises
:class:`WeightsError` with one line: the file and what is wrong. Writing is atomic (a temporary
file renamed over the target).
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from perception.model import ConfigError, DetectorConfig, YoloDetector, build_model
from .errors import PerceptionError

MAGIC = "scmp-sim-detector-weights"
FORMAT_VERSION = 1


class WeightsError(PerceptionError):
    """A weights file that cannot be used; the message is one line naming the file."""

    def __init__(self, path, what: str):
        self.path = str(path)
        self.what = " ".join(str(what).split())
        super().__init__(f"{self.path}: {self.what}")


@dataclass
class WeightsFile:
    path: Path
    config: DetectorConfig
    state_dict: dict
    metadata: dict = field(default_factory=dict)
    sha256: str = ""
    train_state: dict | None = None

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.config.names


#: Operating score threshold of a weights file whose metadata names none.
DEFAULT_CONF = 0.25


def operating_conf(weights: "WeightsFile | None") -> float:
    """The file's operating score threshold: ``metadata["operating"]["conf"]`` (chosen when the
    file was made, on a selection split, for the private-region recall target; the model card
    says how), else :data:`DEFAULT_CONF`."""
    try:
        v = float(((weights.metadata or {}).get("operating") or {}).get("conf"))
    except (AttributeError, TypeError, ValueError):
        return DEFAULT_CONF
    return v if 0.0 < v < 1.0 else DEFAULT_CONF


def tensor_sha256(state_dict: dict) -> str:
    h = hashlib.sha256()
    for k in sorted(state_dict):
        t = state_dict[k]
        if not isinstance(t, torch.Tensor):
            raise TypeError(f"{k} is not a tensor")
        t = t.detach().cpu().contiguous()
        h.update(k.encode())
        h.update(str(t.dtype).encode())
        h.update(repr(tuple(t.shape)).encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def _plain(v):
    """Metadata restricted to what weights_only loading accepts (JSON-like values)."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if v is None or isinstance(v, bool):
        return v
    if isinstance(v, str):
        return str(v)                      # plain str (torch.__version__ is a str subclass)
    if isinstance(v, int):
        return int(v)
    if isinstance(v, float):
        return float(v)
    if isinstance(v, torch.Tensor):
        return _plain(v.item() if v.numel() == 1 else v.tolist())
    if isinstance(v, (np.generic, np.ndarray)):
        return _plain(v.tolist())
    return str(v)


def save_weights(path: str | Path, model: torch.nn.Module | dict, config: DetectorConfig,
                 metadata: dict | None = None, train_state: dict | None = None) -> Path:
    """Write a weights file from a model (or its state_dict) and its config."""
    path = Path(path)
    sd = model.state_dict() if isinstance(model, torch.nn.Module) else model
    if getattr(model, "fused", False):
        raise ValueError("save_weights: the model is fused (BatchNorm folded); save the unfused model")
    sd = {k: v.detach().cpu().clone() for k, v in sd.items()}
    obj = {
        "magic": MAGIC,
        "format_version": FORMAT_VERSION,
        "header": {
            "config": config.to_json(),
            "class_names": list(config.names),
            "metadata": _plain(metadata or {}),
            "sha256": tensor_sha256(sd),
            "tensors": len(sd),
        },
        "state_dict": sd,
    }
    if train_state is not None:
        obj["train_state"] = train_state
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _first_line(e: BaseException) -> str:
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(e))
    m = re.search(r"WeightsUnpickler error:\s*([^\n]*)", text)   # the reason may follow on the next line
    if m:   # weights_only refused something: name what, not torch's advice
        what = m.group(1).split(" Please use")[0].strip()
        if not what or what.startswith("Unsupported operand"):   # bytes that are no pickle at all
            return f"no pickled data in it ({what or 'unreadable'})"
        return f"holds objects other than tensors and plain data: {what[:160]}"
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    msg = lines[0] if lines else ""
    return f"{type(e).__name__}: {msg[:160]}" if msg else type(e).__name__


def check_state_dict(path, config: DetectorConfig, state_dict: dict) -> None:
    """Names and shapes of ``state_dict`` against the architecture ``config`` builds."""
    want = {k: tuple(v.shape) for k, v in build_model(config).state_dict().items()}
    have = {k: tuple(v.shape) for k, v in state_dict.items()}
    missing = sorted(set(want) - set(have))
    extra = sorted(set(have) - set(want))
    bad = sorted(k for k in set(want) & set(have) if want[k] != have[k])
    if missing or extra or bad:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing (e.g. {missing[0]})")
        if extra:
            parts.append(f"{len(extra)} unexpected (e.g. {extra[0]})")
        if bad:
            parts.append(f"{len(bad)} of the wrong shape (e.g. {bad[0]}: file {list(have[bad[0]])}, "
                         f"config {list(want[bad[0]])})")
        raise WeightsError(path, "tensors do not fit the architecture of its config: " + "; ".join(parts))
    for k, v in state_dict.items():
        if v.is_floating_point() and not torch.isfinite(v).all():
            raise WeightsError(path, f"tensor {k} has non-finite values")


_ARCH_FIELDS = ("names", "width", "depth", "strides", "anchors", "act", "neck", "spp", "base_channels")


def config_differences(a: DetectorConfig, b: DetectorConfig, fields=_ARCH_FIELDS) -> list[str]:
    return [f for f in fields if getattr(a, f) != getattr(b, f)]


def load_weights(path: str | Path, expected: DetectorConfig | None = None, train_state: bool = False) -> WeightsFile:
    """Read and check a weights file. ``expected``: a config the file must match (architecture,
    classes, anchors; not the input size); ``train_state``: also return the training state."""
    path = Path(path)
    if not path.exists():
        raise WeightsError(path, "no such file")
    if not path.is_file():
        raise WeightsError(path, "not a file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds for truncated / foreign files
        raise WeightsError(path, f"not a readable weights file (truncated, corrupt or another format; {_first_line(e)})") from None
    if not isinstance(obj, dict) or obj.get("magic") != MAGIC:
        raise WeightsError(path, f"not a detector weights file (no '{MAGIC}' magic; a plain checkpoint or another model?)")
    ver = obj.get("format_version")
    if not isinstance(ver, int) or isinstance(ver, bool):
        raise WeightsError(path, "format version missing")
    if ver > FORMAT_VERSION or ver < 1:
        raise WeightsError(path, f"format version {ver} not supported (this build reads 1..{FORMAT_VERSION})")
    header, sd = obj.get("header"), obj.get("state_dict")
    if not isinstance(header, dict) or not isinstance(sd, dict):
        raise WeightsError(path, "header or state_dict missing")
    for key, typ in (("config", str), ("class_names", list), ("sha256", str), ("metadata", dict)):
        if not isinstance(header.get(key), typ):
            raise WeightsError(path, f"header field {key!r} missing or of the wrong type")
    if not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in sd.items()):
        raise WeightsError(path, "state_dict holds something other than named tensors")
    try:
        config = DetectorConfig.from_json(header["config"])
    except ConfigError as e:
        raise WeightsError(path, f"bad config in header ({e})") from None
    if list(config.names) != [str(n) for n in header["class_names"]]:
        raise WeightsError(path, f"class names {header['class_names']} disagree with the config's {list(config.names)}")
    digest = tensor_sha256(sd)
    if digest != header["sha256"]:
        raise WeightsError(path, f"tensor payload checksum mismatch (sha256 {digest[:12]}..., header says "
                                 f"{header['sha256'][:12]}...): the file is corrupt")
    check_state_dict(path, config, sd)
    if expected is not None:
        diff = config_differences(config, expected)
        if diff:
            f = diff[0]
            raise WeightsError(path, f"wrong architecture: {f} is {getattr(config, f)!r} in the file, "
                                     f"{getattr(expected, f)!r} expected" + (f" (and {len(diff) - 1} more)" if len(diff) > 1 else ""))
    ts = obj.get("train_state") if train_state else None
    if train_state and ts is not None and not isinstance(ts, dict):
        raise WeightsError(path, "train_state is not a mapping")
    return WeightsFile(path=path, config=config, state_dict=sd, metadata=dict(header["metadata"]),
                       sha256=digest, train_state=ts)


def load_model(path: str | Path, expected: DetectorConfig | None = None,
               train_state: bool = False) -> tuple[YoloDetector, WeightsFile]:
    """An eval-mode model (not fused) with the file's weights, and the file's contents (with its
    training state when ``train_state``)."""
    wf = load_weights(path, expected, train_state)
    model = build_model(wf.config)
    try:
        model.load_state_dict(wf.state_dict, strict=True)
    except RuntimeError as e:  # checked above; kept for safety
        raise WeightsError(path, f"weights do not load into the model ({_first_line(e)})") from None
    return model.eval(), wf
