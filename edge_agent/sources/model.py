"""Loading a user-supplied ONNX lane model and its card into an onnxruntime session.

The card is a YAML or JSON file next to the model (``model.lane.yaml``, ``model.lane.yml``,
``model.lane.json``, ``model.yaml`` or ``model.json`` for ``model.onnx``) or given explicitly.  The
session is created here, at the edge, and handed to the pure pipeline; the card and the graph are
checked against each other before anything runs (:class:`OnnxLaneDetector`).  Nothing is downloaded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edge_agent.errors import ModelError
from edge_agent.pipeline.onnx.card import ModelCard
from edge_agent.pipeline.onnx.detector import OnnxLaneDetector
from edge_agent.sources.textfile import load_json, load_yaml

SIDECAR_SUFFIXES = (".lane.yaml", ".lane.yml", ".lane.json", ".yaml", ".yml", ".json")


@dataclass(frozen=True)
class LaneModel:
    path: Path
    card_path: Path
    card: ModelCard
    session: Any  # onnxruntime.InferenceSession

    def detector(self, batch_size: int = 1) -> OnnxLaneDetector:
        return OnnxLaneDetector(self.session, self.card, batch_size, where=f"model {self.path}")


def find_card(model_path: Path) -> Path:
    stem = model_path.with_suffix("")
    for suffix in SIDECAR_SUFFIXES:
        candidate = stem.parent / (stem.name + suffix)
        if candidate.is_file():
            return candidate
    names = ", ".join(stem.name + s for s in SIDECAR_SUFFIXES[:3])
    raise ModelError(f"model {model_path}: no model card next to it (looked for {names}); pass --card")


def load_card(path: str | Path) -> ModelCard:
    card_path = Path(path)
    where = f"model card {card_path}"
    load = load_json if card_path.suffix.lower() == ".json" else load_yaml
    return ModelCard.from_dict(load(card_path, where, ModelError), where=where)


def load_lane_model(
    model_path: str | Path, card_path: str | Path | None = None, providers: list[str] | None = None
) -> LaneModel:
    """Session + card, checked against each other; ModelError on any mismatch."""
    path = Path(model_path)
    if not path.is_file():
        raise ModelError(f"model {path}: no such file")
    card_file = Path(card_path) if card_path is not None else find_card(path)
    card = load_card(card_file)
    import onnxruntime as ort

    try:
        options = ort.SessionOptions()
        options.log_severity_level = 3  # errors only: its warnings are not the user's to act on
        session = ort.InferenceSession(str(path), options, providers=providers or ["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own error types for unreadable graphs
        raise ModelError(f"model {path}: not a usable ONNX model: {exc}") from exc
    model = LaneModel(path, card_file, card, session)
    model.detector()  # checks input size, output names and family shapes now, not at the first frame
    return model
