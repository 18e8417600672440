#!/usr/bin/env python3
"""INT8 static quantization of the laser-spot detector (issue 30).

Takes the float ONNX export (``assets/models/laser-spot-float.onnx``: input ``images``
[1, 3, H, W] float RGB 0-1, output ``output0`` [1, 4+nc, N] with cx, cy, w, h
in input pixels then the class scores, no NMS) and writes a QDQ INT8 model for
ONNX Runtime's CPU provider:

- ``onnxruntime.quantization.shape_inference.quant_pre_process`` first (ONNX
  shape inference + ORT basic optimisation; the model's shapes are static, so
  the symbolic pass is skipped: it gives the same bytes and needs no sympy);
- ``quantize_static``, QDQ format, per-channel symmetric INT8 weights, QUInt8
  (asymmetric) activations, MinMax calibration. U8 activations x S8 weights is
  MLAS's fast path on x86 (AVX2/AVX-512 VNNI); QInt8 activations measured 2.5x
  slower than QUInt8 (and slower than float) on the station's CPU;
- the detection head's tail stays float: every node of the Detect module
  (``/model.N/``, the module whose node writes the output) outside its
  per-level ``cv2``/``cv3`` branches and the ASFF blocks (the DFL softmax and
  conv, the box decode, the final Concat of pixel boxes with 0-1 scores), plus
  the last 1x1 conv of each ``cv2``/``cv3`` branch (box-distribution and class
  logits). Quantizing the final Concat alone puts boxes (0-128 px) and scores
  (0-1) on one scale and zeroes every score.

Calibration data is a ``ylgs dataset`` output folder (``images/*/*.jpg``; its
crops should be the model's input size, e.g. ``--size 128``), read in sorted
order, converted to RGB float 0-1 with Pillow; crops of another size are
letterboxed (grey 114) to the model's input, as the Rust detector does. Same
inputs and the same onnxruntime, onnx and Pillow versions give the same output
bytes (checked: two runs, onnxruntime 1.31.1, onnx 1.24.0, Pillow 13.0.0).

Needs onnxruntime, onnx, numpy and Pillow: ``.cache/train-venv``
(training/requirements.txt) has them all; ``.cache/venv`` lacks Pillow.

Example (repository root)::

    ylgs dataset --out .cache/calib-s21 --n 400 --seed 21 --size 128 \\
        --composites 0.5 --val-fraction 0
    python training/quantize.py assets/models/laser-spot-float.onnx .cache/calib-s21 \\
        assets/models/laser-spot.onnx

Prints one JSON line: {"out", "sha256", "calibration_images", ...}.
"""

import argparse
import glob
import hashlib
import json
import os
import re
import sys
import tempfile

import numpy as np
import onnx
import onnxruntime
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process


def load_images(folder, hw, limit):
    """Calibration inputs [1, 3, H, W] float32 RGB 0-1, in sorted file order."""
    try:
        from PIL import Image
    except ImportError:
        sys.exit("quantize.py needs Pillow to read the dataset's JPEGs (pip install pillow)")
    paths = sorted(glob.glob(os.path.join(folder, "images", "*", "*.jpg")))
    paths += sorted(glob.glob(os.path.join(folder, "images", "*", "*.png")))
    if not paths:
        sys.exit(f"no images under {folder}/images/*/ (expected a `ylgs dataset` output)")
    if limit:
        paths = paths[:limit]
    mh, mw = hw
    out = []
    for p in paths:
        img = np.asarray(Image.open(p).convert("RGB"), dtype=np.float32) / 255.0
        h, w, _ = img.shape
        if (h, w) != (mh, mw):
            # Letterbox like src/vision/yolo.rs: scale to fit, nearest, pad 114.
            s = min(mw / w, mh / h)
            nw, nh = max(1, round(w * s)), max(1, round(h * s))
            ys = np.clip(((np.arange(nh) + 0.5) / s - 0.5).round().astype(int), 0, h - 1)
            xs = np.clip(((np.arange(nw) + 0.5) / s - 0.5).round().astype(int), 0, w - 1)
            canvas = np.full((mh, mw, 3), 114.0 / 255.0, dtype=np.float32)
            y0, x0 = (mh - nh) // 2, (mw - nw) // 2
            canvas[y0 : y0 + nh, x0 : x0 + nw] = img[ys][:, xs]
            img = canvas
        out.append(np.ascontiguousarray(img.transpose(2, 0, 1))[None])
    return out


class Reader(CalibrationDataReader):
    def __init__(self, name, batches):
        self.name, self.batches, self.i = name, batches, 0

    def get_next(self):
        if self.i >= len(self.batches):
            return None
        self.i += 1
        return {self.name: self.batches[self.i - 1]}

    def rewind(self):
        self.i = 0


def float_nodes(model, keep_last_convs_float=True):
    """Names of the Detect-head nodes left in float (see the module docstring)."""
    out_name = model.graph.output[0].name
    producer = next(n for n in model.graph.node if out_name in n.output)
    m = re.match(r"(/model\.\d+/)", producer.name)
    if not m:
        sys.exit(f"cannot find the Detect module from the output node {producer.name!r}")
    prefix = m.group(1)
    head = [n for n in model.graph.node if n.name.startswith(prefix)]
    tail = [n.name for n in head if not any(s in n.name for s in ("/cv2.", "/cv3.", "/asff"))]
    last = [n.name for n in head if re.search(r"/cv[23]\.\d+/cv[23]\.\d+\.2/Conv$", n.name)]
    return tail + (last if keep_last_convs_float else [])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", help="float ONNX model (e.g. assets/models/laser-spot-float.onnx)")
    ap.add_argument("calib", help="calibration folder: a `ylgs dataset` output")
    ap.add_argument("out", help="path of the INT8 model to write")
    ap.add_argument("--max-images", type=int, default=0, help="use at most this many images (0: all)")
    ap.add_argument(
        "--quantize-last-convs",
        action="store_true",
        help="also quantize the last conv of each cv2/cv3 head branch (slightly less accurate, same speed)",
    )
    a = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="ylgs-quant.") as tmp:
        pre = os.path.join(tmp, "pre.onnx")
        quant_pre_process(a.model, pre, skip_symbolic_shape=True)
        model = onnx.load(pre)
        inp = model.graph.input[0]
        dims = [d.dim_value for d in inp.type.tensor_type.shape.dim]
        hw = (dims[2] or 128, dims[3] or 128)
        batches = load_images(a.calib, hw, a.max_images)
        exclude = float_nodes(model, keep_last_convs_float=not a.quantize_last_convs)
        del model
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        quantize_static(
            pre,
            a.out,
            Reader(inp.name, batches),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
            nodes_to_exclude=exclude,
        )
    onnx.checker.check_model(a.out)
    with open(a.out, "rb") as f:
        sha = hashlib.sha256(f.read()).hexdigest()
    print(
        json.dumps(
            {
                "out": a.out,
                "sha256": sha,
                "bytes": os.path.getsize(a.out),
                "calibration_images": len(batches),
                "float_nodes": len(exclude),
                "onnxruntime": onnxruntime.__version__,
            }
        )
    )


if __name__ == "__main__":
    main()
