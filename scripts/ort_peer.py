#!/usr/bin/env python3
"""Peer benchmark: the same ONNX spot model run by onnxruntime from Python
(the stack the paper's authors used), doing the same per-frame work as the
Rust tracking detector: crop the ROI from a BGR frame, convert to RGB
float CHW in 0-1, run, decode boxes above the confidence threshold.

usage: ort_peer.py MODEL FRAME.raw WIDTH HEIGHT X0 Y0 SIZE RUNS [SESSION]
SESSION is `rust` (default: the Rust detector's session settings) or
`default` (onnxruntime's own defaults, as a Python program gets them).
Prints {"median_ms": ..., "run_only_ms": ..., "runs": N, "session": ...,
"onnxruntime": version}; run_only_ms is the median of the inference call
alone on a prepared input (the part both sides spend in the same library).
"""
import json
import sys
import time

import numpy as np
import onnxruntime as ort


def session(model, kind):
    so = ort.SessionOptions()
    if kind == "rust":
        # The Rust detector's session (src/vision/yolo.rs YoloParams): one
        # intra-op thread, one inter-op thread, no spin-waiting between runs,
        # every graph optimization (Python's default level).
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        so.add_session_config_entry("session.inter_op.allow_spinning", "0")
    elif kind != "default":
        sys.exit(f"ort_peer.py: SESSION must be rust or default, not {kind!r}")
    return ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])


def median_ms(f, runs):
    for _ in range(10):
        f()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        times.append((time.perf_counter() - t) * 1000.0)
    times.sort()
    return times[len(times) // 2]


def main():
    model, frame, w, h, x0, y0, size, runs = sys.argv[1:9]
    kind = sys.argv[9] if len(sys.argv) > 9 else "rust"
    w, h, x0, y0, size, runs = map(int, (w, h, x0, y0, size, runs))
    img = np.fromfile(frame, dtype=np.uint8).reshape(h, w, 3)
    sess = session(model, kind)
    name = sess.get_inputs()[0].name
    _, _, mh, mw = sess.get_inputs()[0].shape

    def prepare():
        crop = img[y0 : y0 + size, x0 : x0 + size, ::-1]
        if size != mh:
            idx = (np.arange(mh) * size / mh).astype(np.int64)
            crop = crop[idx][:, idx]
        return np.ascontiguousarray(crop.transpose(2, 0, 1), dtype=np.float32)[None] / 255.0

    def once():
        out = sess.run(None, {name: prepare()})[0][0]
        scores = out[4:].max(axis=0)
        keep = scores >= 0.25
        boxes = out[:4, keep].T
        order = np.argsort(-scores[keep])
        return boxes[order]

    full = median_ms(once, runs)
    x = prepare()
    run_only = median_ms(lambda: sess.run(None, {name: x}), runs)
    print(
        json.dumps(
            {
                "median_ms": full,
                "run_only_ms": run_only,
                "runs": runs,
                "session": kind,
                "onnxruntime": ort.__version__,
            }
        )
    )


if __name__ == "__main__":
    main()
