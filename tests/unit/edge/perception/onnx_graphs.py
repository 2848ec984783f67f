"""Tiny ONNX graphs for the decoder tests: an image input, and outputs that are fixed tensors.

Each output is ``ReduceMean(input) · 0 + C``: it depends on the input (so the graph is a real
model that onnxruntime runs on the preprocessed frame) but always equals the constant C.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper


def const_model(
    path: Path, input_shape: list[int | str], outputs: dict[str, np.ndarray], input_name: str = "input"
) -> Path:
    nodes = [
        helper.make_node("ReduceMean", [input_name], ["mean"], keepdims=0),
        helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
    ]
    inits = [numpy_helper.from_array(np.array(0.0, dtype=np.float32), "zero")]
    graph_outputs = []
    for name, value in outputs.items():
        arr = np.asarray(value, dtype=np.float32)
        inits.append(numpy_helper.from_array(arr, f"{name}_const"))
        nodes.append(helper.make_node("Add", ["nothing", f"{name}_const"], [name]))
        graph_outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(arr.shape)))
    graph = helper.make_graph(
        nodes,
        "lanes",
        [helper.make_tensor_value_info(input_name, TensorProto.FLOAT, input_shape)],
        graph_outputs,
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    path.write_bytes(model.SerializeToString())
    return path


def clrnet_ground_lines(camera, offsets: list[float], score: float = 0.9, cut: float = 0.5) -> np.ndarray:
    """A CLRNet ``pred`` tensor whose lanes are the ground lines ``y = c`` (m, vehicle frame) of ``offsets``
    as ``camera`` sees them, for a card that crops the top ``cut`` of the frame; every other prior is
    background."""
    rows = np.arange(72)
    v = camera.height * (cut + (1 - rows / 71) * (1 - cut))  # source row of each model row
    pred = np.zeros((1, 192, 78), np.float32)
    pred[0, :, 0:2] = (3.0, -3.0)
    xs = np.linspace(2.0, 200.0, 4000)
    for k, c in enumerate(offsets):
        # The column where the ground line y = c crosses each of those rows.
        px = camera.vehicle_to_image(np.column_stack([xs, np.full_like(xs, c)]))
        u = np.interp(v, px[::-1, 1], px[::-1, 0])
        pred[0, k, 0:2] = (0.0, float(np.log(score / (1 - score))))
        pred[0, k, 5] = 1.0
        pred[0, k, 6:] = u / camera.width
    return pred
