#!/usr/bin/env python3
"""Renders ChArUco calibration views of a known camera, independently of ylgs.

The board (7 x 5 squares of 30 mm, 22 mm DICT_6X6_250 markers) is drawn by
OpenCV's own CharucoBoard (opencv-contrib-python), printed on a sheet with a
white margin and seen through a known pinhole + Brown-Conrady lens: every
output pixel is supersampled, undistorted to a ray, intersected with the board
plane and the sheet sampled there. Some views show only part of the board.

Usage: charuco_views.py OUT_DIR   (writes view-NN.png and truth.json)
"""
import json
import os
import sys

import cv2
import numpy as np

WIDTH, HEIGHT = 1280, 720
K = np.array([[1052.0, 0.0, 651.3], [0.0, 1047.5, 352.8], [0.0, 0.0, 1.0]])
DIST = np.array([-0.19, 0.08, 0.0006, -0.0004, -0.012])
SQUARES = (7, 5)
SQUARE_MM, MARKER_MM = 30.0, 22.0
PX_PER_MM = 8  # sheet texture resolution
MARGIN_MM = 15.0  # white paper around the board
SUPERSAMPLE = 3


def board_sheet():
    """The board as OpenCV draws it, on a white sheet; texture px = (mm + margin) * PX_PER_MM."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    board = cv2.aruco.CharucoBoard(SQUARES, SQUARE_MM, MARKER_MM, dictionary)
    size = (int(SQUARES[0] * SQUARE_MM * PX_PER_MM), int(SQUARES[1] * SQUARE_MM * PX_PER_MM))
    img = board.generateImage(size, marginSize=0, borderBits=1)
    # The drawing must put board (x, y) mm at texture (x, y) * PX_PER_MM (no flip).
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary).detectMarkers(img)
    obj = board.getObjPoints()
    first = int(np.flatnonzero(ids.ravel() == board.getIds()[0])[0])
    drawn = corners[first].reshape(4, 2) / PX_PER_MM
    assert np.abs(drawn - np.asarray(obj[0])[:, :2]).max() < 0.5, (drawn, obj[0])
    pad = int(MARGIN_MM * PX_PER_MM)
    return cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255), board


def rays():
    """Undistorted normalized rays (x, y) of the supersampled output grid."""
    s = SUPERSAMPLE
    u = (np.arange(WIDTH * s) + 0.5) / s - 0.5
    v = (np.arange(HEIGHT * s) + 0.5) / s - 0.5
    uu, vv = np.meshgrid(u, v)
    pts = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 40, 1e-9)
    und = cv2.undistortPointsIter(pts, K, DIST, None, None, crit).reshape(HEIGHT * s, WIDTH * s, 2)
    return und[..., 0], und[..., 1]


def render(sheet, rx, ry, rvec, tvec, rng):
    """One view: the sheet at board pose (rvec, tvec) in the camera frame."""
    r, _ = cv2.Rodrigues(rvec)
    h = np.column_stack([r[:, 0], r[:, 1], tvec.ravel()])
    hinv = np.linalg.inv(h)
    a = hinv[0, 0] * rx + hinv[0, 1] * ry + hinv[0, 2]
    b = hinv[1, 0] * rx + hinv[1, 1] * ry + hinv[1, 2]
    c = hinv[2, 0] * rx + hinv[2, 1] * ry + hinv[2, 2]
    ok = c > 1e-9  # in front of the camera
    x_mm = np.where(ok, a / np.where(ok, c, 1.0), -1e6)
    y_mm = np.where(ok, b / np.where(ok, c, 1.0), -1e6)
    mapx = ((x_mm + MARGIN_MM) * PX_PER_MM - 0.5).astype(np.float32)
    mapy = ((y_mm + MARGIN_MM) * PX_PER_MM - 0.5).astype(np.float32)
    background = 70
    big = cv2.remap(sheet, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                    borderValue=background).astype(np.float32)
    img = cv2.resize(big, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    # Paper is not perfectly white, ink not perfectly black; uneven light.
    img = 25.0 + img * (200.0 / 255.0)
    gy, gx = np.mgrid[0:HEIGHT, 0:WIDTH]
    light = 0.85 + 0.15 * np.cos((gx - rng.uniform(0, WIDTH)) / WIDTH * 2.0)
    img = img * light
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    img += rng.normal(0.0, 1.5, img.shape)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def pose(rng, centre_px, distance_mm, tilt_deg):
    """A board pose whose centre is seen at `centre_px`, `distance_mm` away."""
    axis = rng.normal(size=3)
    axis[2] = 0.0
    axis /= np.linalg.norm(axis)
    tilt = cv2.Rodrigues(axis * np.radians(tilt_deg))[0]
    spin = cv2.Rodrigues(np.array([0.0, 0.0, np.radians(rng.uniform(-25, 25))]))[0]
    r = tilt @ spin
    centre_mm = np.array([SQUARES[0] * SQUARE_MM / 2.0, SQUARES[1] * SQUARE_MM / 2.0, 0.0])
    ray = cv2.undistortPoints(np.array([[centre_px]], dtype=np.float64), K, DIST).ravel()
    target = np.array([ray[0], ray[1], 1.0]) * distance_mm
    t = target - r @ centre_mm
    return cv2.Rodrigues(r)[0], t.reshape(3, 1)


def visible_corners(board, rvec, tvec):
    pts, _ = cv2.projectPoints(board.getChessboardCorners(), rvec, tvec, K, DIST)
    p = pts.reshape(-1, 2)
    return int(np.sum((p[:, 0] >= 0) & (p[:, 0] < WIDTH) & (p[:, 1] >= 0) & (p[:, 1] < HEIGHT)))


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(20261216)
    sheet, board = board_sheet()
    rx, ry = rays()
    views = []
    total = len(board.getChessboardCorners())
    # Full views over the image, then views running off its edges.
    plan = [(u, v, False) for v in (0.25, 0.5, 0.75) for u in (0.2, 0.5, 0.8)]
    plan += [(0.35, 0.4, False), (0.65, 0.6, False), (0.5, 0.3, False), (0.3, 0.7, False),
             (0.7, 0.3, False)]
    plan += [(0.06, 0.5, True), (0.94, 0.45, True), (0.5, 0.06, True), (0.55, 0.94, True),
             (0.1, 0.12, True), (0.9, 0.88, True)]
    for i, (fu, fv, partial) in enumerate(plan):
        for _ in range(200):
            d = rng.uniform(420.0, 620.0) if not partial else rng.uniform(330.0, 450.0)
            rvec, tvec = pose(rng, (fu * WIDTH, fv * HEIGHT), d, rng.uniform(10.0, 40.0))
            seen = visible_corners(board, rvec, tvec)
            if (not partial and seen == total) or (partial and 15 <= seen <= total - 4):
                break
        else:
            raise SystemExit(f"no pose found for view {i}")
        name = f"view-{i:02d}.png"
        cv2.imwrite(os.path.join(out, name), render(sheet, rx, ry, rvec, tvec, rng))
        views.append({"file": name, "partial": partial, "corners_in_view": seen})
    truth = {
        "fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "dist": DIST.tolist(),
        "width": WIDTH, "height": HEIGHT, "squares": list(SQUARES), "square_mm": SQUARE_MM,
        "marker_mm": MARKER_MM, "dictionary": "DICT_6X6_250", "corners": total, "views": views,
        "opencv": cv2.__version__,
    }
    with open(os.path.join(out, "truth.json"), "w") as f:
        json.dump(truth, f, indent=1)


if __name__ == "__main__":
    main()
