"""A lane detector around an injected ONNX session and its model card.

The session (an ``onnxruntime.InferenceSession`` in production, anything with the same three methods in
tests) is created at the edge, by :mod:`edge_agent.sources.model`; this module only feeds it tensors and
decodes what comes back, so it stays free of I/O.  The card and the graph are checked against each
other when the detector is built (input size, output names, output shapes of the family) and each
output is checked again when it arrives: a model that disagrees with its card raises ModelError.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from edge_agent.errors import ModelError
from edge_agent.pipeline.image_lanes import ImageLane
from edge_agent.pipeline.onnx.card import ModelCard
from edge_agent.pipeline.onnx.decoders import decode_anchor_lanes, decode_ufldv2
from edge_agent.pipeline.onnx.preprocess import InputGeometry, preprocess
from edge_agent.pipeline.onnx.shapes import check_output_shape


class TensorInfo(Protocol):
    @property
    def name(self) -> str: ...

    @property
    def shape(self) -> Sequence[Any]: ...


class SessionLike(Protocol):
    def get_inputs(self) -> Sequence[TensorInfo]: ...

    def get_outputs(self) -> Sequence[TensorInfo]: ...

    def run(self, output_names: list[str] | None, input_feed: dict[str, Any]) -> list[Any]: ...


class OnnxLaneDetector:
    """Image lanes (source pixels, score) for batches of frames."""

    def __init__(self, session: SessionLike, card: ModelCard, batch_size: int = 1, where: str = "model") -> None:
        if batch_size < 1:
            raise ValueError("batch size must be at least 1")
        self.session = session
        self.card = card
        self.where = where
        self._input = self._pick_input()
        self._output_names = self._resolve_outputs()
        first = self._input.shape[0] if len(self._input.shape) else 1
        fixed_batch = isinstance(first, int)
        two_d_laneatt = card.family == "laneatt" and any(
            len(o.shape) == 2 for o in session.get_outputs() if o.name == self._output_names["pred"]
        )
        self.batch_size = 1 if (fixed_batch and first == 1) or two_d_laneatt else batch_size
        # An export with a fixed batch takes exactly that many images: a short last batch is padded.
        self._fixed_batch = fixed_batch and first != 1
        if self._fixed_batch:
            self.batch_size = int(first)

    def _pick_input(self) -> TensorInfo:
        inputs = list(self.session.get_inputs())
        if not inputs:
            raise ModelError(f"{self.where}: the graph has no input")
        wanted = self.card.input.name
        chosen = inputs[0] if wanted is None else next((i for i in inputs if i.name == wanted), None)
        if chosen is None:
            raise ModelError(f"{self.where}: no input named {wanted!r} (inputs: {', '.join(i.name for i in inputs)})")
        shape = list(chosen.shape)
        if len(shape) != 4:
            raise ModelError(f"{self.where}: input {chosen.name!r} has shape {tuple(shape)}, expected (N, 3, H, W)")
        h, w = self.card.input.hw
        for got, want, what in ((shape[1], 3, "channels"), (shape[2], h, "height"), (shape[3], w, "width")):
            if isinstance(got, int) and got != want:
                raise ModelError(f"{self.where}: input {chosen.name!r} {what} is {got}, the card says {want}")
        return chosen

    def _resolve_outputs(self) -> dict[str, str]:
        outputs = list(self.session.get_outputs())
        names = [o.name for o in outputs]
        resolved: dict[str, str] = {}
        for key, ref in self.card.outputs.items():
            if isinstance(ref, int):
                if not 0 <= ref < len(outputs):
                    raise ModelError(f"{self.where}: output index {ref} for {key!r}, but the graph has {len(outputs)}")
                resolved[key] = names[ref]
            elif ref in names:
                resolved[key] = ref
            else:
                raise ModelError(f"{self.where}: no output named {ref!r} for {key!r} (outputs: {', '.join(names)})")
            shape = next(o.shape for o in outputs if o.name == resolved[key])
            check_output_shape(self.card, key, list(shape), self.where)
        return resolved

    def detect(self, images: list[npt.NDArray[np.uint8]]) -> list[list[ImageLane]]:
        """Lanes of each image, in order."""
        out: list[list[ImageLane]] = []
        for start in range(0, len(images), self.batch_size):
            out.extend(self._run(images[start : start + self.batch_size]))
        return out

    def _run(self, batch: list[npt.NDArray[np.uint8]]) -> list[list[ImageLane]]:
        n = len(batch)
        if self._fixed_batch and n < self.batch_size:
            batch = batch + [batch[-1]] * (self.batch_size - n)  # the copies' lanes are not decoded
        tensor, geometry = preprocess(batch, self.card.input)
        keys = list(self._output_names)
        try:
            results = self.session.run([self._output_names[k] for k in keys], {self._input.name: tensor})
        except Exception as exc:  # onnxruntime raises its own exception types for bad feeds
            raise ModelError(f"{self.where}: inference failed: {exc}") from exc
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in zip(keys, results, strict=True)}
        for key, arr in arrays.items():
            check_output_shape(self.card, key, list(arr.shape), self.where)
        return [self._decode(arrays, i, geometry) for i in range(n)]

    def _decode(self, arrays: dict[str, npt.NDArray[np.float64]], i: int, geometry: InputGeometry) -> list[ImageLane]:
        if self.card.family == "ufldv2":
            return decode_ufldv2({k: v[i] for k, v in arrays.items()}, self.card, geometry)
        pred = arrays["pred"]
        per_image = pred if pred.ndim == 2 else pred[i]
        if pred.ndim == 3 and pred.shape[0] <= i:
            raise ModelError(f"{self.where}: output 'pred' has batch {pred.shape[0]} for {i + 1} images")
        return decode_anchor_lanes(per_image, self.card, geometry)
