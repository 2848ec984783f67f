"""The model card: what a user-supplied lane model expects and emits (lane-detection notes §1.7).

Shapes cannot reveal normalisation, colour order or crop, so every ONNX model comes with a card.  The
card is a mapping (read from YAML or JSON by :mod:`edge_agent.sources.model`) with ``family``,
``input``, ``outputs`` and ``decoder``; any key left out takes the family's default below, unknown
keys are errors (a typo must not silently fall back to a default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Literal, cast, get_args

from edge_agent.errors import ModelError

Family = Literal["clrnet", "laneatt", "ufldv2"]
RoiMode = Literal["cut_top", "full", "resize_bottom_crop"]
FAMILIES: tuple[str, ...] = get_args(Family)

_INPUT_DEFAULTS: dict[str, dict[str, Any]] = {
    "clrnet": {
        "hw": (320, 800),
        "color": "bgr",
        "mean": (0.0, 0.0, 0.0),
        "std": (1.0, 1.0, 1.0),
        "roi": {"mode": "cut_top", "cut_top_frac": 270 / 590},
    },
    "laneatt": {
        "hw": (360, 640),
        "color": "bgr",
        "mean": (0.0, 0.0, 0.0),
        "std": (1.0, 1.0, 1.0),
        "roi": {"mode": "full"},
    },
    "ufldv2": {
        "hw": (320, 1600),
        "color": "rgb",
        "mean": (0.485, 0.456, 0.406),
        "std": (0.229, 0.224, 0.225),
        "roi": {"mode": "resize_bottom_crop", "crop_ratio": 0.6},
    },
}
_DECODER_DEFAULTS: dict[str, dict[str, Any]] = {
    "clrnet": {
        "scores": "logits",
        "length_normalised": True,
        "x_units": "normalised",
        "conf_threshold": 0.4,
        "nms_thres_px": 50.0,
        "max_lanes": 4,
    },
    "laneatt": {
        "scores": "probs",
        "length_normalised": False,
        "x_units": "pixels",
        "conf_threshold": 0.5,
        "nms_thres_px": 50.0,
        "max_lanes": 4,
    },
    "ufldv2": {
        "num_row": 72,
        "num_col": 81,
        "num_cell_row": 200,
        "num_cell_col": 100,
        "row_anchor": (0.42, 1.0),
        "col_anchor": (0.0, 1.0),
    },
}
_OUTPUT_DEFAULTS: dict[str, dict[str, str | int]] = {
    "clrnet": {"pred": 0},
    "laneatt": {"pred": 0},
    "ufldv2": {"loc_row": "loc_row", "loc_col": "loc_col", "exist_row": "exist_row", "exist_col": "exist_col"},
}


@dataclass(frozen=True)
class InputSpec:
    hw: tuple[int, int]
    color: Literal["bgr", "rgb"]
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    mode: RoiMode
    name: str | None = None
    scale: float = 1.0 / 255.0
    interp: Literal["linear", "area", "nearest"] = "linear"
    cut_top_frac: float = 0.0
    crop_ratio: float = 1.0
    box_px: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class DecoderSpec:
    num_points: int = 72
    scores: Literal["logits", "probs"] = "logits"
    length_normalised: bool = True
    x_units: Literal["normalised", "pixels"] = "normalised"
    conf_threshold: float = 0.4
    nms_thres_px: float = 50.0
    max_lanes: int = 4
    num_row: int = 72
    num_col: int = 81
    num_cell_row: int = 200
    num_cell_col: int = 100
    row_anchor: tuple[float, float] = (0.42, 1.0)
    col_anchor: tuple[float, float] = (0.0, 1.0)
    row_lanes: tuple[int, ...] = (1, 2)
    col_lanes: tuple[int, ...] = (0, 3)
    row_min_frac: float = 0.5
    col_min_frac: float = 0.25
    local_width: int = 1


@dataclass(frozen=True)
class ModelCard:
    family: Family
    input: InputSpec
    outputs: dict[str, str | int]
    decoder: DecoderSpec

    @classmethod
    def from_dict(cls, data: Any, where: str = "model card") -> ModelCard:
        if not isinstance(data, dict):
            raise ModelError(f"{where}: expected a mapping with family, input, outputs and decoder")
        _no_unknown(data, {"family", "input", "outputs", "decoder"}, where)
        family = data.get("family")
        if family not in FAMILIES:
            raise ModelError(f"{where}: family must be one of {', '.join(FAMILIES)}, got {family!r}")
        fam = cast(Family, family)
        spec_in = _input_spec(fam, data.get("input") or {}, f"{where}: input")
        outputs = _outputs(fam, data.get("outputs"), f"{where}: outputs")
        decoder = _decoder_spec(fam, data.get("decoder") or {}, f"{where}: decoder")
        return cls(fam, spec_in, outputs, decoder)


def _no_unknown(data: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ModelError(f"{where}: unknown key(s) {', '.join(unknown)}")


def _is_number(value: Any) -> bool:
    # YAML reads "abc", "yes" and ".nan" as a str, a bool and a float NaN: none is a usable number.
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _number(value: Any, where: str) -> float:
    if not _is_number(value):
        raise ModelError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _numbers(value: Any, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n or not all(_is_number(v) for v in value):
        raise ModelError(f"{where} must be a list of {n} finite numbers, got {value!r}")
    return tuple(float(v) for v in value)


def _integers(value: Any, n: int, where: str) -> tuple[int, ...]:
    # 320.7 would be truncated to 320 without a word: a size is a whole number of pixels.
    if (
        not isinstance(value, (list, tuple))
        or len(value) != n
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    ):
        raise ModelError(f"{where} must be a list of {n} integers, got {value!r}")
    return tuple(value)


def _input_spec(family: Family, raw: Any, where: str) -> InputSpec:
    if not isinstance(raw, dict):
        raise ModelError(f"{where} must be a mapping")
    _no_unknown(raw, {"name", "hw", "color", "scale", "mean", "std", "interp", "roi"}, where)
    merged = {**_INPUT_DEFAULTS[family], **{k: v for k, v in raw.items() if k != "roi"}}
    raw_roi = raw.get("roi") or {}
    if not isinstance(raw_roi, dict):
        raise ModelError(f"{where}.roi must be a mapping (mode, cut_top_frac, crop_ratio, box_px), got {raw_roi!r}")
    roi = {**_INPUT_DEFAULTS[family]["roi"], **raw_roi}
    _no_unknown(roi, {"mode", "cut_top_frac", "crop_ratio", "box_px"}, f"{where}.roi")
    h, w = _integers(merged["hw"], 2, f"{where}.hw")
    if not (8 <= h <= 4096 and 8 <= w <= 4096):
        raise ModelError(f"{where}.hw {h}x{w} is not a plausible input size")
    if merged["color"] not in ("bgr", "rgb"):
        raise ModelError(f"{where}.color must be bgr or rgb, got {merged['color']!r}")
    std = _numbers(merged["std"], 3, f"{where}.std")
    if min(std) <= 0:
        raise ModelError(f"{where}.std must be positive, got {std}")
    if roi["mode"] not in ("cut_top", "full", "resize_bottom_crop"):
        raise ModelError(f"{where}.roi.mode must be cut_top, full or resize_bottom_crop, got {roi['mode']!r}")
    cut = _number(roi.get("cut_top_frac", 0.0), f"{where}.roi.cut_top_frac")
    crop = _number(roi.get("crop_ratio", 1.0), f"{where}.roi.crop_ratio")
    if not (0.0 <= cut < 0.95 and 0.05 < crop <= 1.0):
        raise ModelError(f"{where}.roi: cut_top_frac must be in [0, 0.95) and crop_ratio in (0.05, 1]")
    box = roi.get("box_px")
    box_t = None if box is None else cast(tuple[float, float, float, float], _numbers(box, 4, f"{where}.roi.box_px"))
    if box_t is not None and not (box_t[2] > box_t[0] and box_t[3] > box_t[1]):
        raise ModelError(f"{where}.roi.box_px {box_t} is empty")
    interp = merged.get("interp", "linear")
    if interp not in ("linear", "area", "nearest"):
        raise ModelError(f"{where}.interp must be linear, area or nearest, got {interp!r}")
    scale = merged.get("scale", 1.0 / 255.0)
    if not _is_number(scale) or not scale > 0:
        raise ModelError(f"{where}.scale must be a positive number, got {scale!r}")
    name = merged.get("name")
    return InputSpec(
        hw=(h, w),
        color=merged["color"],
        mean=cast(tuple[float, float, float], _numbers(merged["mean"], 3, f"{where}.mean")),
        std=cast(tuple[float, float, float], std),
        mode=roi["mode"],
        name=None if name is None else str(name),
        scale=float(scale),
        interp=interp,
        cut_top_frac=cut,
        crop_ratio=crop,
        box_px=box_t,
    )


def _outputs(family: Family, raw: Any, where: str) -> dict[str, str | int]:
    defaults = _OUTPUT_DEFAULTS[family]
    if raw is None:
        return dict(defaults)
    if not isinstance(raw, dict):
        raise ModelError(f"{where} must map {', '.join(defaults)} to output names or indices")
    _no_unknown(raw, set(defaults), where)
    out = {**defaults, **raw}
    for key, value in out.items():
        if isinstance(value, bool) or not isinstance(value, (str, int)):
            raise ModelError(f"{where}.{key} must be an output name or index, got {value!r}")
    return out


_DECODER_FLOATS = ("conf_threshold", "nms_thres_px", "row_min_frac", "col_min_frac")


def _decoder_spec(family: Family, raw: Any, where: str) -> DecoderSpec:
    if not isinstance(raw, dict):
        raise ModelError(f"{where} must be a mapping")
    allowed = {f.name for f in fields(DecoderSpec)}
    _no_unknown(raw, allowed, where)
    merged = {**_DECODER_DEFAULTS[family], **raw}
    typed: dict[str, Any] = {}
    for f in fields(DecoderSpec):
        if f.name not in merged:
            continue
        value = merged[f.name]
        if f.name in ("row_anchor", "col_anchor"):
            value = _numbers(value, 2, f"{where}.{f.name}")
        elif f.name in _DECODER_FLOATS:
            value = _number(value, f"{where}.{f.name}")
        elif f.name == "length_normalised" and not isinstance(value, bool):
            raise ModelError(f"{where}.length_normalised must be true or false, got {value!r}")
        elif f.name in ("row_lanes", "col_lanes"):
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, int) and v >= 0 for v in value):
                raise ModelError(f"{where}.{f.name} must be a list of lane indices")
            value = tuple(value)
        typed[f.name] = value
    spec = DecoderSpec(**typed)
    _check_decoder(spec, where)
    return spec


def _check_decoder(spec: DecoderSpec, where: str) -> None:
    problems = []
    if spec.scores not in ("logits", "probs"):
        problems.append(f"scores must be logits or probs, got {spec.scores!r}")
    if spec.x_units not in ("normalised", "pixels"):
        problems.append(f"x_units must be normalised or pixels, got {spec.x_units!r}")
    for name in ("conf_threshold", "row_min_frac", "col_min_frac"):
        if not 0.0 <= getattr(spec, name) <= 1.0:
            problems.append(f"{name} {getattr(spec, name)} is outside 0..1")
    if not spec.nms_thres_px > 0:
        problems.append(f"nms_thres_px must be positive, got {spec.nms_thres_px}")
    for name in ("num_points", "max_lanes", "num_row", "num_col", "num_cell_row", "num_cell_col"):
        value = getattr(spec, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            problems.append(f"{name} must be a positive integer, got {value!r}")
    if not (isinstance(spec.local_width, int) and spec.local_width >= 0):
        problems.append(f"local_width must be a non-negative integer, got {spec.local_width!r}")
    if problems:
        raise ModelError(f"{where}: " + "; ".join(problems))
