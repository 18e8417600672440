# YOLO11n + CBAM after each backbone C3k2 + DySample in the neck + ASFF detection head
# (the paper's improved YOLO11).
# Derived from ultralytics/cfg/models/11/yolo11.yaml (Ultralytics 8.4.190, AGPL-3.0),
# nc 1, scale n only (the file name's "yolo11n" selects it). Custom layers (CBAM,
# DySample, ASFFDetect) need ylgs_modules.register() first. Their YAML arguments
# are not width-scaled, so the channel counts below are scale n's.
# CBAM after each backbone C3k2 shifts later indices: backbone P3/P4/P5 outputs
# are layers 6, 9, 14 (were 4, 6, 10), head outputs 20, 23, 26 (were 16, 19, 22).

nc: 1 # laser spot
scales:
  # [depth, width, max_channels]
  n: [0.50, 0.25, 1024]

backbone:
  # [from, repeats, module, args]
  - [-1, 1, Conv, [64, 3, 2]] # 0-P1/2
  - [-1, 1, Conv, [128, 3, 2]] # 1-P2/4
  - [-1, 2, C3k2, [256, False, 0.25]] # 2
  - [-1, 1, CBAM, [64]] # 3 (C3k2 out: 256 x width 0.25 = 64 ch)
  - [-1, 1, Conv, [256, 3, 2]] # 4-P3/8
  - [-1, 2, C3k2, [512, False, 0.25]] # 5
  - [-1, 1, CBAM, [128]] # 6 P3 out to the neck (128 ch)
  - [-1, 1, Conv, [512, 3, 2]] # 7-P4/16
  - [-1, 2, C3k2, [512, True]] # 8
  - [-1, 1, CBAM, [128]] # 9 P4 out to the neck (128 ch)
  - [-1, 1, Conv, [1024, 3, 2]] # 10-P5/32
  - [-1, 2, C3k2, [1024, True]] # 11
  - [-1, 1, CBAM, [256]] # 12 (256 ch)
  - [-1, 1, SPPF, [1024, 5]] # 13
  - [-1, 2, C2PSA, [1024]] # 14 P5 out to the neck

head:
  - [-1, 1, DySample, [256, 2, 4]] # 15 replaces nn.Upsample; C2PSA out 256 ch, scale 2, groups 4
  - [[-1, 9], 1, Concat, [1]] # 16 cat backbone P4 (CBAM 9)
  - [-1, 2, C3k2, [512, False]] # 17

  - [-1, 1, DySample, [128, 2, 4]] # 18 replaces nn.Upsample; C3k2 17 out 128 ch
  - [[-1, 6], 1, Concat, [1]] # 19 cat backbone P3 (CBAM 6)
  - [-1, 2, C3k2, [256, False]] # 20 (P3/8-small)

  - [-1, 1, Conv, [256, 3, 2]] # 21
  - [[-1, 17], 1, Concat, [1]] # 22 cat head P4
  - [-1, 2, C3k2, [512, False]] # 23 (P4/16-medium)

  - [-1, 1, Conv, [512, 3, 2]] # 24
  - [[-1, 14], 1, Concat, [1]] # 25 cat head P5
  - [-1, 2, C3k2, [1024, True]] # 26 (P5/32-large)

  - [[20, 23, 26], 1, ASFFDetect, [nc]] # 27 (P3, P4, P5)
