#!/usr/bin/env python3
"""Write a Markdown model card beside an exported laser-spot ONNX model.

train.py calls write_model_card() after --export. Standalone, it rebuilds the
card from a run's metrics.json (and export.json when present):

  python training/model_card.py --metrics runs/full/metrics.json --onnx assets/models/spot-160.onnx

The card is <onnx without .onnx>.md: architecture, input/output interface,
data path and image counts, epochs, wall time, machine, val metrics and the
exact commands.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _fmt(v, nd=4):
    return "n/a" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))


def _rel(path, cwd) -> str:
    """`path` relative to `cwd` when it lies under it."""
    try:
        return str(Path(path).relative_to(cwd)) if cwd else str(path)
    except ValueError:
        return str(path)


def _spot_images(data_yaml) -> int | None:
    """How many train images hold a spot (a non-empty YOLO label file)."""
    try:
        import yaml

        d = yaml.safe_load(Path(data_yaml).read_text())
        images = Path(d.get("path", Path(data_yaml).parent)) / d["train"]
        labels = Path(str(images).replace("/images/", "/labels/"))
        return sum(1 for f in labels.glob("*.txt") if f.read_text().strip())
    except Exception:  # the card is still written without the count
        return None


def write_model_card(
    onnx_path,
    metrics: dict,
    export: dict | None = None,
    export_command: str | None = None,
    variant: str | None = None,
    architecture: str | None = None,
) -> Path:
    """Write <onnx_path stem>.md next to onnx_path and return its path."""
    onnx_path = Path(onnx_path)
    export = export or {}
    m = metrics
    variant = variant or m.get("variant", "?")
    # The exported input size can differ from the training size: the model is
    # fully convolutional, so it may be exported for a smaller tracking ROI.
    train_imgsz = m.get("imgsz")
    imgsz = export.get("input", [None, [0, 0, train_imgsz, train_imgsz]])[1][2] or train_imgsz
    mach = m.get("machine", {})
    epochs_s = sorted(m.get("train_epoch_s") or [])
    median_epoch = epochs_s[len(epochs_s) // 2] if epochs_s else None
    spots = _spot_images(m.get("data"))
    out_shape = export.get("output", ["output0", ["1", "4+nc", "N"]])[1]
    lines = [
        f"# Model card: {onnx_path.name}",
        "",
        "Laser-spot detector for the YLGS station (one class, `laser`), trained with",
        "`training/train.py` (Ultralytics 8.4, CPU).",
        "",
        "## Architecture",
        "",
        f"- Variant: `{variant}` (`{Path(m.get('model_yaml', '?')).name}`)",
        f"- {architecture or m.get('architecture', '')}",
        f"- Parameters: {m.get('params', 'n/a'):,}" if isinstance(m.get("params"), int) else "- Parameters: n/a",
        "",
        "## Interface",
        "",
        f"- Input `images` [1, 3, {imgsz}, {imgsz}], float32 RGB in 0-1 (resize/letterbox to {imgsz} x {imgsz}).",
        f"- Output `output0` {out_shape}: per anchor cx, cy, w, h in input pixels, then the class score "
        "(sigmoid); no NMS in the graph.",
        f"- ONNX opset {export.get('opset', 'n/a')}, {export.get('size_bytes', 0) / 1e6:.1f} MB; "
        f"onnx.checker: {export.get('checker', 'n/a')}; ONNX Runtime: {export.get('onnxruntime', 'n/a')}"
        + (
            f" (max |ORT - PyTorch|: boxes {export['max_abs_diff_vs_torch']['boxes_px']:.2e} px, "
            f"scores {export['max_abs_diff_vs_torch']['scores']:.2e})"
            if "max_abs_diff_vs_torch" in export
            else ""
        )
        + ".",
        "",
        "## Data",
        "",
        f"- Dataset YAML: `{_rel(m.get('data', 'n/a'), m.get('cwd'))}`; "
        f"{m.get('train_images', 'n/a')} train images, {m.get('val_images', 'n/a')} val"
        + (f"; {spots} of the train images hold a spot, the rest are hard negatives" if spots is not None else ""),
        f"- Rendered by `ylgs dataset` as {train_imgsz} × {train_imgsz} px crops at native resolution (no",
        "  resizing), train and val from different seeds (`scripts/train-model.sh`: 11 and 12): different",
        "  plates, torch poses, conditions (lab, flashlight, arc, fume), exposures, photographs and crops.",
        "  Half of each (`--composites 0.5`) are real photographs of Debian's opencv-doc (`examples/data`)",
        "  with spots, glare blooms, glints, a blue sticker or haze composited in linear light; the twelve",
        "  photographs the detector tests use are left out. A spot inside a saturated region (no pixel",
        "  below 240 within 4 px) is labelled as no spot.",
        "",
        "## Training",
        "",
        f"- Epochs: {m.get('epochs', 'n/a')} (run: {m.get('epochs_run', 'n/a')}), image size {train_imgsz}, "
        f"batch {m.get('batch', 'n/a')}, seed {m.get('seed', 'n/a')}, from scratch (no pretrained weights), FP32",
        f"- Mosaic off for the last {m.get('close_mosaic', 'n/a')} epochs; augmentation: "
        + ", ".join(f"{k} {v}" for k, v in (m.get("augment") or {}).items()),
        f"- Wall time: {_fmt(m.get('wall_s'), 1)} s training (incl. per-epoch validation), "
        f"{_fmt(m.get('train_s_per_image_epoch'))} s per training image per epoch"
        + (
            f"; median epoch {median_epoch:.1f} s (the machine is shared: the median is the idle cost)"
            if median_epoch is not None
            else ""
        ),
        f"- Machine: {mach.get('platform', 'n/a')}, {mach.get('processor', '')}, {mach.get('cpu_count', 'n/a')} CPUs "
        f"(torch {mach.get('torch', '?')}, {mach.get('torch_threads', '?')} threads; ultralytics "
        f"{mach.get('ultralytics', '?')})",
        "",
        f"## Validation metrics (val split, best.pt, at the {train_imgsz} px training size)",
        "",
        "| precision | recall | mAP@0.5 | mAP@0.5:0.95 |",
        "| ---: | ---: | ---: | ---: |",
        f"| {_fmt(m.get('precision'), 3)} | {_fmt(m.get('recall'), 3)} | {_fmt(m.get('map50'), 3)} "
        f"| {_fmt(m.get('map50_95'), 3)} |",
        "",
    ]
    if imgsz != train_imgsz:
        lines += [
            f"## Exported at {imgsz} px",
            "",
            f"Trained on {train_imgsz} px crops, exported with a {imgsz} px input: the network is fully",
            "convolutional and sees the image at native resolution either way, so the engine's tracking",
            f"ROI is {imgsz} px. Held-out accuracy of the export on real-photo composites: `cargo test",
            "--release --test vision trained_yolo -- --nocapture` (figures in docs/RESULTS.md).",
            "",
        ]
    lines += [
        "## Commands",
        "",
        "`make model` reproduces this model (`scripts/train-model.sh`: the two `ylgs dataset` calls,",
        "then, in the repository root):",
        "",
        "```sh",
        m.get("command", "# training command not recorded"),
    ]
    if export_command and export_command != m.get("command"):
        lines.append(export_command)
    lines += [
        "```",
        "",
        "Training is seeded and deterministic on one machine (two runs gave identical weights); on",
        "another CPU float rounding differs, so expect the same metrics within noise rather than the",
        "same bytes.",
        "",
    ]
    card = onnx_path.with_suffix(".md")
    card.write_text("\n".join(lines))
    return card


def main():
    p = argparse.ArgumentParser(description="Write a model card beside an exported ONNX model.")
    p.add_argument("--metrics", required=True, help="metrics.json of the training run")
    p.add_argument("--onnx", required=True, help="the exported ONNX file")
    p.add_argument("--export-json", help="export.json of the export (default: beside metrics.json)")
    a = p.parse_args()
    metrics = json.loads(Path(a.metrics).read_text())
    ej = Path(a.export_json) if a.export_json else Path(a.metrics).with_name("export.json")
    export = json.loads(ej.read_text()) if ej.exists() else None
    print(write_model_card(a.onnx, metrics, export, export_command=(export or {}).get("command")))


if __name__ == "__main__":
    main()
