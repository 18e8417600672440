#!/usr/bin/env python3
"""Builds the small *fixture* laser-spot model used by the tests until the
trained detector ships: a real ONNX graph with the Ultralytics detection
export's interface (input "images" [1,3,320,320] RGB 0-1, output
"output0" [1, 4+nc, N] with nc = 1, no NMS), so loading, running,
decoding, NMS and refinement are exercised for real.

It is not trained. One strided convolution computes a centre-surround
(difference of Gaussians) response of the red excess R - (G + B)/2, which a
laser spot's red halo has and white glare does not; a sigmoid turns it into
the class score; boxes are the fixed 14 px cells of a stride-4 grid.

usage: python3 training/make_fixture_model.py assets/models/fixture-spot-320.onnx
"""
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

SIZE = 320
STRIDE = 4
K = 16
PAD = 6
GRID = (SIZE + 2 * PAD - K) // STRIDE + 1  # 80


def dog_kernel():
    c = (K - 1) / 2.0 - 0.5  # centre of the cell (continuous px)
    y, x = np.mgrid[0:K, 0:K].astype(np.float64)
    r2 = (x - c) ** 2 + (y - c) ** 2
    g1 = np.exp(-r2 / (2 * 2.0**2))
    g2 = np.exp(-r2 / (2 * 5.0**2))
    dog = g1 / g1.sum() - g2 / g2.sum()
    return dog


def main(out):
    dog = dog_kernel()
    w = np.zeros((1, 3, K, K), np.float32)
    w[0, 0] = dog
    w[0, 1] = -0.5 * dog
    w[0, 2] = -0.5 * dog
    # A typical halo (sigma 3 px, red excess 0.35) gives about this response:
    y, x = np.mgrid[0:K, 0:K].astype(np.float64)
    c = (K - 1) / 2.0 - 0.5
    halo = 0.35 * np.exp(-((x - c) ** 2 + (y - c) ** 2) / (2 * 3.0**2))
    typical = float((dog * halo).sum())
    gain = 8.0 / typical  # sigmoid(gain * (r - 0.4 typical)) ~ 0.99 at typical
    bias = np.array([-0.4 * typical * gain], np.float32)
    w *= gain

    j = np.arange(GRID)
    cx, cy = np.meshgrid(STRIDE * j + 2.0, STRIDE * j + 2.0)
    boxes = np.stack([cx.ravel(), cy.ravel(), np.full(GRID * GRID, 14.0), np.full(GRID * GRID, 14.0)])
    boxes = boxes.reshape(1, 4, GRID * GRID).astype(np.float32)

    nodes = [
        helper.make_node("Conv", ["images", "w", "b"], ["resp"], strides=[STRIDE, STRIDE], pads=[PAD] * 4),
        helper.make_node("Sigmoid", ["resp"], ["score"]),
        helper.make_node("Reshape", ["score", "score_shape"], ["score_flat"]),
        helper.make_node("Concat", ["boxes", "score_flat"], ["output0"], axis=1),
    ]
    graph = helper.make_graph(
        nodes,
        "ylgs-fixture-spot",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, SIZE, SIZE])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 5, GRID * GRID])],
        initializer=[
            numpy_helper.from_array(w, "w"),
            numpy_helper.from_array(bias, "b"),
            numpy_helper.from_array(boxes, "boxes"),
            numpy_helper.from_array(np.array([1, 1, GRID * GRID], np.int64), "score_shape"),
        ],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="ylgs")
    model.ir_version = 8
    model.metadata_props.append(onnx.StringStringEntryProto(key="names", value="{0: 'laser'}"))
    onnx.checker.check_model(model)
    onnx.save(model, out)
    print(f"wrote {out}: input [1,3,{SIZE},{SIZE}], output [1,5,{GRID * GRID}]")

    # A model of the wrong shape (boxes transposed to [1, N, 5]) for the
    # detector's shape check.
    wrong = helper.make_graph(
        nodes[:-1]
        + [
            helper.make_node("Concat", ["boxes", "score_flat"], ["cat"], axis=1),
            helper.make_node("Transpose", ["cat"], ["output0"], perm=[0, 2, 1]),
        ],
        "ylgs-fixture-wrong-shape",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, SIZE, SIZE])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, GRID * GRID, 5])],
        initializer=list(graph.initializer),
    )
    wm = helper.make_model(wrong, opset_imports=[helper.make_opsetid("", 17)], producer_name="ylgs")
    wm.ir_version = 8
    onnx.checker.check_model(wm)
    wrong_path = out.replace("fixture-spot-320", "fixture-wrong-shape")
    onnx.save(wm, wrong_path)
    print(f"wrote {wrong_path}: output [1,{GRID * GRID},5]")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "assets/models/fixture-spot-320.onnx")
