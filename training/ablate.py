#!/usr/bin/env python3
"""Ablation of the laser-spot detector: train the variants one after another, tabulate.

Each variant runs train.py in its own process (same data, imgsz, epochs,
batch, seed, workers) into OUT/<variant>/; its log goes to
OUT/<variant>/train.log. The Markdown table (variant, params, P, R,
mAP@0.5, mAP@0.5:0.95, wall time, s per image per epoch) goes to --table and
the collected metrics.json files to --json (default: the table's path with
.json).

usage:
  python training/ablate.py --data DATA_YAML --imgsz 160 --epochs 8 --batch 16 \
      --out runs/ablation --table runs/ablation/ablation.md [--seed 0] [--workers 0] \
      [--variants baseline cbam cbam_dysample full] [--verbose]
"""

from __future__ import annotations

import argparse
import json
import platform
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
VARIANTS = ("baseline", "cbam", "cbam_dysample", "full")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True)
    p.add_argument("--imgsz", type=int, default=320)
    p.add_argument("--epochs", type=int, default=100)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads, passed to train.py")
    p.add_argument("--out", required=True, help="one sub-directory per variant")
    p.add_argument("--table", required=True, help="Markdown table to write")
    p.add_argument("--json", help="collected metrics (default: --table with .json)")
    p.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    p.add_argument("--verbose", action="store_true", help="echo each run's log")
    a = p.parse_args(argv)

    out = Path(a.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    table = Path(a.table)
    json_path = Path(a.json) if a.json else table.with_suffix(".json")
    rows, failed = [], []
    for v in a.variants:
        vdir = out / v
        vdir.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, str(HERE / "train.py"), "--data", a.data, "--variant", v, "--imgsz", str(a.imgsz),
               "--epochs", str(a.epochs), "--batch", str(a.batch), "--out", str(vdir), "--seed", str(a.seed),
               "--workers", str(a.workers)]  # fmt: skip
        if a.threads:
            cmd += ["--threads", str(a.threads)]
        print(f"[{v}] {' '.join(cmd)}", flush=True)
        t = time.perf_counter()
        with open(vdir / "train.log", "w") as log:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
            tail = []
            for line in proc.stdout:
                log.write(line)
                tail = (tail + [line])[-30:]
                if a.verbose:
                    sys.stdout.write(line)
            rc = proc.wait()
        mfile = vdir / "metrics.json"
        if rc != 0 or not mfile.exists():
            failed.append(v)
            print(f"[{v}] FAILED (rc {rc}) after {time.perf_counter() - t:.0f} s; last lines of {vdir / 'train.log'}:")
            sys.stdout.write("".join(tail))
            continue
        m = json.loads(mfile.read_text())
        rows.append(m)
        print(f"[{v}] params {m['params']:,}  P {m['precision']:.3f}  R {m['recall']:.3f}  mAP50 {m['map50']:.3f}  "
              f"mAP50-95 {m['map50_95']:.3f}  {m['wall_s']:.0f} s", flush=True)  # fmt: skip

    write_table(table, rows, a, failed)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps({"runs": rows, "failed": failed}, indent=2) + "\n")
    print(f"wrote {table} and {json_path}")
    return 1 if failed else 0


def write_table(path: Path, rows: list[dict], a, failed: list[str]):
    mach = rows[0]["machine"] if rows else {}
    n = (rows[0]["train_images"], rows[0]["val_images"]) if rows else ("?", "?")
    lines = [
        "# Laser-spot detector ablation",
        "",
        f"Data `{Path(a.data)}` ({n[0]} train / {n[1]} val images), imgsz {a.imgsz}, {a.epochs} epochs, "
        f"batch {a.batch}, seed {a.seed}, from scratch on CPU "
        f"({mach.get('platform', platform.platform())}, {mach.get('cpu_count', os.cpu_count())} CPUs, "
        f"{mach.get('torch_threads', '?')} torch threads). Metrics on the val split with best.pt.",
        "",
        "| variant | params | P | R | mAP@0.5 | mAP@0.5:0.95 | wall time (s) | s / image / epoch |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for m in rows:
        spe = m.get("train_s_per_image_epoch")
        lines.append(
            f"| {m['variant']} | {m['params']:,} | {m['precision']:.3f} | {m['recall']:.3f} | {m['map50']:.3f} "
            f"| {m['map50_95']:.3f} | {m['wall_s']:.1f} | {spe if spe is not None else 'n/a'} |"
        )
    for v in failed:
        lines.append(f"| {v} | failed | | | | | | |")
    lines += [
        "",
        "Variants: baseline = YOLO11n; cbam = + CBAM after each backbone C3k2; cbam_dysample = + DySample "
        "replacing both neck upsamplings; full = + ASFF detection head. Wall time is training including per-epoch "
        "validation; s / image / epoch is the training pass only.",
        "",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
