#!/usr/bin/env python3
"""Train, validate and export one variant of the laser-spot detector (CPU, offline).

Variants (model YAMLs beside this file):

  baseline       yolo11n-spot.yaml                 YOLO11n, nc 1
  cbam           yolo11n-cbam.yaml                 + CBAM after each backbone C3k2
  cbam_dysample  yolo11n-cbam-dysample.yaml        + DySample for both neck upsamplings
  full           yolo11n-cbam-dysample-asff.yaml   + ASFF detection head (the paper's model)

usage:
  python training/train.py --data DATA_YAML --variant full --imgsz 160 --epochs 15 \
      --batch 16 --out runs/full [--seed 0] [--workers 0] [--export assets/models/spot-160.onnx]
  python training/train.py --data DATA_YAML --variant full --imgsz 128 --out runs/full \
      --weights runs/full/train/weights/best.pt --export spot-128.onnx   # export only

Writes DIR/metrics.json (precision, recall, mAP@0.5, mAP@0.5:0.95 on the val
split, image counts, timings, machine, parameter count); Ultralytics' run
directory is DIR/train (weights in DIR/train/weights) and DIR/val. With
--export, best.pt is exported to ONNX (opset 17, fixed [1,3,imgsz,imgsz],
no NMS: input "images" RGB 0-1, output "output0" [1, 4+nc, N] with boxes
cx, cy, w, h in input pixels then class scores), checked with onnx.checker and,
when onnxruntime is importable, run once and compared with PyTorch; a model
card (model_card.py) is written beside the ONNX file.

Ultralytics downloads nothing here: YOLO_OFFLINE=1, YOLO_AUTOINSTALL=0,
settings sync and integrations off, its font check replaced by a no-op,
pretrained=False, amp=False, plots=False. Its settings live in
DIR/.ultralytics unless YOLO_CONFIG_DIR is set.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import shutil
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

VARIANTS = {
    "baseline": "yolo11n-spot.yaml",
    "cbam": "yolo11n-cbam.yaml",
    "cbam_dysample": "yolo11n-cbam-dysample.yaml",
    "full": "yolo11n-cbam-dysample-asff.yaml",
}

ARCHITECTURE = {
    "baseline": "YOLO11n (Ultralytics 8.4 yolo11.yaml, scale n), 1 class.",
    "cbam": "YOLO11n, 1 class, with CBAM (Woo et al., ECCV 2018; Ultralytics' implementation) after each of the "
    "four backbone C3k2 blocks.",
    "cbam_dysample": "YOLO11n, 1 class, with CBAM after each backbone C3k2 block and DySample (Liu et al., ICCV "
    "2023; 'lp' style, static scope 0.25, scale 2, 4 groups) replacing both nearest-neighbour upsamplings of "
    "the neck.",
    "full": "YOLO11n, 1 class, with CBAM after each backbone C3k2 block, DySample ('lp', scope 0.25, scale 2, "
    "4 groups) replacing both neck upsamplings, and an ASFF detection head (Liu et al. 2019: adaptive spatial "
    "feature fusion of P3/P4/P5 before Ultralytics' Detect) - the paper's improved YOLO11.",
}

# Augmentation for one small, round, red-ish spot: flips are free (the spot is
# symmetric), colour jitter is small (the red hue is the cue, hue barely
# moves), mosaic is fine (it keeps object size), no rotation/shear/perspective
# and only mild scale jitter (the spot's size in pixels is informative).
AUGMENT = dict(
    hsv_h=0.005,
    hsv_s=0.3,
    hsv_v=0.3,
    degrees=0.0,
    translate=0.1,
    scale=0.2,
    shear=0.0,
    perspective=0.0,
    flipud=0.5,
    fliplr=0.5,
    bgr=0.0,
    mosaic=1.0,
    mixup=0.0,
    cutmix=0.0,
    copy_paste=0.0,
)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="dataset YAML (path, train, val, names), e.g. from `ylgs dataset`")
    p.add_argument("--variant", required=True, choices=sorted(VARIANTS, key=list(VARIANTS).index))
    p.add_argument("--imgsz", type=int, default=320, help="square train/val/export size, multiple of 32")
    p.add_argument("--epochs", type=int, default=100)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--out", required=True, help="output directory (metrics.json, train/, val/)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=0, help="dataloader worker processes (0: main process)")
    p.add_argument(
        "--close-mosaic",
        type=int,
        default=None,
        help="train the last N epochs without mosaic (default: min(10, epochs // 5), so short runs keep mosaic "
        "throughout and long runs end on whole images)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default: Ultralytics' min(8, cpus - 1), which leaves a core for data loading)",
    )
    p.add_argument(
        "--nbs",
        type=int,
        default=64,
        help="nominal batch size: Ultralytics accumulates gradients over round(nbs / batch) batches per optimizer "
        "step (default 64, as Ultralytics); lower it for tiny datasets, where 64 leaves almost no steps",
    )
    p.add_argument("--patience", type=int, default=100, help="early stop after N epochs without improvement")
    p.add_argument("--export", metavar="ONNX_PATH", help="export best.pt to this ONNX file and write its model card")
    p.add_argument("--weights", metavar="PT", help="with --export: export this checkpoint instead of training")
    p.add_argument("--opset", type=int, default=17)
    args = p.parse_args(argv)
    if args.imgsz % 32:
        p.error("--imgsz must be a multiple of 32 (the model's largest stride)")
    if args.weights and not args.export:
        p.error("--weights is only for --export without training")
    return args


# --------------------------------------------------------------------------- offline set-up


def setup_ultralytics(config_dir: Path, threads: int | None = None):
    """Configure Ultralytics to stay offline, then import it and register the custom layers.

    Must run before anything imports ultralytics: the environment variables are
    read at import time.
    """
    os.environ.setdefault("YOLO_CONFIG_DIR", str(config_dir))
    os.environ["YOLO_OFFLINE"] = "1"  # utils.is_online() -> False: no update checks, no downloads attempted
    os.environ["YOLO_AUTOINSTALL"] = "0"  # never pip-install a missing requirement
    os.environ.setdefault("YOLO_VERBOSE", "1")
    import ultralytics.data.utils
    import ultralytics.utils.checks
    import ultralytics.utils.plotting
    from ultralytics import settings

    settings.update(
        {
            "sync": False,  # no analytics events
            "clearml": False,
            "comet": False,
            "dvc": False,
            "mlflow": False,
            "raytune": False,
            "tensorboard": False,
            "wandb": False,
            "vscode_msg": False,
            "openvino_msg": False,
        }
    )

    # check_det_dataset() always calls check_font(), which would try to download
    # Arial.ttf (a network request). Fonts only matter for plots, which are off.
    def no_font(font="Arial.ttf"):
        return None

    for mod in (ultralytics.utils.checks, ultralytics.data.utils, ultralytics.utils.plotting):
        mod.check_font = no_font

    if threads:  # select_device() calls torch.set_num_threads(NUM_THREADS) for CPU training
        import ultralytics.utils.torch_utils

        ultralytics.utils.torch_utils.NUM_THREADS = threads

    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    import ylgs_modules

    ylgs_modules.register()


# --------------------------------------------------------------------------- data


def resolve_data(data_yaml: Path, out: Path):
    """Write DIR/data.yaml with an absolute `path`; return (its path, dict, train count, val count).

    A relative `path` is taken relative to the YAML's folder if that exists,
    else to the working directory; a missing one means the YAML's folder.
    """
    import yaml

    d = yaml.safe_load(data_yaml.read_text())
    base = data_yaml.resolve().parent
    p = d.get("path")
    if p is None:
        root = base
    else:
        p = Path(p).expanduser()
        root = p if p.is_absolute() else (base / p if (base / p).exists() else Path.cwd() / p)
    d["path"] = str(root.resolve())
    for split in ("train", "val"):
        if split not in d:
            sys.exit(f"{data_yaml}: no '{split}' split")
    resolved = out / "data.yaml"
    resolved.write_text(yaml.safe_dump(d, sort_keys=False))
    return resolved, d, count_images(root, d["train"]), count_images(root, d["val"])


def count_images(root: Path, split) -> int:
    from ultralytics.data.utils import IMG_FORMATS

    n = 0
    for s in split if isinstance(split, list) else [split]:
        q = Path(s) if Path(s).is_absolute() else root / s
        if q.is_dir():
            n += sum(1 for f in q.rglob("*") if f.suffix[1:].lower() in IMG_FORMATS)
        elif q.suffix == ".txt":
            n += sum(1 for line in q.read_text().splitlines() if line.strip())
        elif q.is_file():
            n += 1
    return n


def machine() -> dict:
    import torch
    import ultralytics

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "ultralytics": ultralytics.__version__,
    }


def command_line() -> str:
    return shlex.join([Path(sys.executable).name if sys.executable else "python", *sys.argv])


# --------------------------------------------------------------------------- train + val


def train(args, out: Path) -> dict:
    from ultralytics import YOLO

    data_yaml, data, n_train, n_val = resolve_data(Path(args.data), out)
    yaml_path = HERE / VARIANTS[args.variant]
    model = YOLO(str(yaml_path), task="detect")
    n_params = sum(p.numel() for p in model.model.parameters())

    epoch_s = []
    t_epoch = {}
    model.add_callback("on_train_epoch_start", lambda tr: t_epoch.__setitem__("t", time.perf_counter()))
    model.add_callback("on_train_epoch_end", lambda tr: epoch_s.append(time.perf_counter() - t_epoch["t"]))

    close_mosaic = args.close_mosaic if args.close_mosaic is not None else min(10, args.epochs // 5)
    t0 = time.perf_counter()
    model.train(
        data=str(data_yaml),
        epochs=args.epochs,
        imgsz=args.imgsz,
        batch=args.batch,
        workers=args.workers,
        seed=args.seed,
        deterministic=True,
        device="cpu",
        project=str(out),
        name="train",
        exist_ok=True,
        pretrained=False,
        amp=False,
        plots=False,
        val=True,
        cache=False,
        close_mosaic=close_mosaic,
        patience=args.patience,
        nbs=args.nbs,
        verbose=True,
        **AUGMENT,
    )
    wall_s = time.perf_counter() - t0
    trainer = model.trainer
    best = Path(trainer.best) if Path(trainer.best).exists() else Path(trainer.last)

    # Validate the saved checkpoint on the val split (a fresh load also proves
    # best.pt unpickles with the custom layers).
    t1 = time.perf_counter()
    res = YOLO(str(best)).val(
        data=str(data_yaml),
        split="val",
        imgsz=args.imgsz,
        batch=args.batch,
        workers=args.workers,
        device="cpu",
        plots=False,
        project=str(out),
        name="val",
        exist_ok=True,
        verbose=False,
    )
    val_s = time.perf_counter() - t1
    epochs_run = len(epoch_s)
    metrics = {
        "variant": args.variant,
        "model_yaml": str(yaml_path),
        "architecture": ARCHITECTURE[args.variant],
        "params": n_params,
        "precision": float(res.box.mp),
        "recall": float(res.box.mr),
        "map50": float(res.box.map50),
        "map50_95": float(res.box.map),
        "epochs": args.epochs,
        "epochs_run": epochs_run,
        "imgsz": args.imgsz,
        "batch": args.batch,
        "seed": args.seed,
        "workers": args.workers,
        "close_mosaic": close_mosaic,
        "nbs": args.nbs,
        "augment": AUGMENT,
        "data": str(Path(args.data).resolve()),
        "data_path": data["path"],
        "train_images": n_train,
        "val_images": n_val,
        "wall_s": round(wall_s, 2),
        "val_s": round(val_s, 2),
        "train_epoch_s": [round(s, 2) for s in epoch_s],
        "train_s_per_image_epoch": round(sum(epoch_s) / epochs_run / n_train, 4) if epochs_run and n_train else None,
        "val_speed_ms_per_image": {k: round(v, 2) for k, v in res.speed.items()},
        "machine": machine(),
        "weights": str(best),
        "command": command_line(),
        "cwd": str(Path.cwd()),
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print(f"wrote {out / 'metrics.json'}")
    return metrics


# --------------------------------------------------------------------------- export


def export(best_pt: Path, onnx_path: Path, imgsz: int, opset: int, val_image: Path | None = None) -> dict:
    """Export best_pt to ONNX at onnx_path and check it; returns a summary of the checks."""
    import numpy as np
    import onnx
    import torch
    from ultralytics import YOLO

    yolo = YOLO(str(best_pt))
    nc = len(yolo.names)
    f = yolo.export(
        format="onnx",
        imgsz=imgsz,
        opset=opset,
        simplify=True,
        dynamic=False,
        nms=None,  # 8.4: None = no NMS in the graph, one-to-many output [1, 4+nc, N]; False would ask for an NMS-free end2end head
        batch=1,
        device="cpu",
    )
    onnx_path.parent.mkdir(parents=True, exist_ok=True)
    if Path(f).resolve() != onnx_path.resolve():
        shutil.copyfile(f, onnx_path)

    m = onnx.load(str(onnx_path))
    onnx.checker.check_model(m, full_check=True)

    def dims(v):
        return [d.dim_value if d.HasField("dim_value") else d.dim_param for d in v.type.tensor_type.shape.dim]

    inputs = [(i.name, dims(i)) for i in m.graph.input]
    outputs = [(o.name, dims(o)) for o in m.graph.output]
    n_anchors = sum((imgsz // s) ** 2 for s in (8, 16, 32))
    want_in = [("images", [1, 3, imgsz, imgsz])]
    want_out = [("output0", [1, 4 + nc, n_anchors])]
    assert inputs == want_in, f"ONNX inputs {inputs}, expected {want_in}"
    assert outputs == want_out, f"ONNX outputs {outputs}, expected {want_out}"
    summary = {
        "onnx": str(onnx_path),
        "opset": max(o.version for o in m.opset_import if o.domain in ("", "ai.onnx")),
        "input": inputs[0],
        "output": outputs[0],
        "ops": sorted({n.op_type for n in m.graph.node}),
        "size_bytes": onnx_path.stat().st_size,
        "metadata": {p.key: p.value for p in m.metadata_props},
        "checker": "ok",
    }

    # One real run in ONNX Runtime, compared with the PyTorch checkpoint on the same input.
    x = np.zeros((1, 3, imgsz, imgsz), np.float32)
    if val_image is not None:
        import cv2

        im = cv2.imread(str(val_image))
        if im is not None:
            im = cv2.resize(im, (imgsz, imgsz), interpolation=cv2.INTER_LINEAR)[:, :, ::-1]  # BGR -> RGB
            x = np.ascontiguousarray(im.transpose(2, 0, 1))[None].astype(np.float32) / 255.0
            summary["ort_input"] = str(val_image)
    try:
        import onnxruntime as ort
    except ImportError:
        summary["onnxruntime"] = "not importable; run check skipped"
        print("onnxruntime not importable: skipped the ONNX Runtime run")
        return summary
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    t = time.perf_counter()
    (y,) = sess.run(["output0"], {"images": x})
    ort_ms = (time.perf_counter() - t) * 1e3
    assert list(y.shape) == [1, 4 + nc, n_anchors], f"ONNX Runtime output {y.shape}"
    net = YOLO(str(best_pt)).model.float().eval()
    with torch.no_grad():
        yt = net(torch.from_numpy(x))
    yt = (yt[0] if isinstance(yt, (list, tuple)) else yt).numpy()
    k = int(y[0, 4:].max(0).argmax())
    summary.update(
        {
            "onnxruntime": ort.__version__,
            "ort_output_shape": list(y.shape),
            "ort_ms_first_run": round(ort_ms, 1),
            "max_abs_diff_vs_torch": {
                "boxes_px": float(np.abs(y[0, :4] - yt[0, :4]).max()),
                "scores": float(np.abs(y[0, 4:] - yt[0, 4:]).max()),
            },
            "top_detection": {"cx_cy_w_h_px": [round(float(v), 2) for v in y[0, :4, k]], "score": float(y[0, 4:, k].max())},
        }
    )
    print(f"ONNX Runtime {ort.__version__}: output0 {list(y.shape)}, max |ort - torch| {summary['max_abs_diff_vs_torch']}")
    return summary


def first_val_image(data_yaml: Path) -> Path | None:
    import yaml
    from ultralytics.data.utils import IMG_FORMATS

    d = yaml.safe_load(data_yaml.read_text())
    root = Path(d["path"])
    for s in d["val"] if isinstance(d["val"], list) else [d["val"]]:
        q = Path(s) if Path(s).is_absolute() else root / s
        if q.is_dir():
            files = sorted(f for f in q.rglob("*") if f.suffix[1:].lower() in IMG_FORMATS)
            if files:
                return files[0]
    return None


# --------------------------------------------------------------------------- main


def main(argv=None):
    args = parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    setup_ultralytics(out / ".ultralytics", args.threads)

    metrics_file = out / "metrics.json"
    if args.weights:
        best = Path(args.weights).resolve()
        metrics = json.loads(metrics_file.read_text()) if metrics_file.exists() else {}
        data_yaml, *_ = resolve_data(Path(args.data), out)
    else:
        metrics = train(args, out)
        best = Path(metrics["weights"])
        data_yaml = out / "data.yaml"

    if args.export:
        onnx_path = Path(args.export).resolve()
        t = time.perf_counter()
        summary = export(best, onnx_path, args.imgsz, args.opset, first_val_image(data_yaml))
        summary["export_s"] = round(time.perf_counter() - t, 2)
        summary["weights"] = str(best)
        summary["command"] = command_line()
        (out / "export.json").write_text(json.dumps(summary, indent=2) + "\n")
        from model_card import write_model_card

        card = write_model_card(
            onnx_path,
            metrics,
            summary,
            export_command=command_line(),
            variant=args.variant,
            architecture=ARCHITECTURE[args.variant],
        )
        print(f"wrote {onnx_path} and {card}")


if __name__ == "__main__":
    main()
