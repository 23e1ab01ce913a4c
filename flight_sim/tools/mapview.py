"""The top-down map: shaded terrain with the forest, the fire sites and base stations, distances."""

from __future__ import annotations

import cv2
import numpy as np

from flight_sim.camera.scene import TEXEL_M, scene_of
from flight_sim.world.sites import VIEW_ALTITUDE

FIRE = (230, 60, 20)
ACTIVE = (255, 210, 0)
BASE = (40, 110, 255)


def hidden_sites(world) -> list[bool]:
    """Site i is hidden when terrain blocks the line from its reference base station at take-off
    altitude to the middle of its flames (the placement rule of ``flight_sim.world.sites``)."""
    out = []
    mid = 0.25 * (world.fire.height if world.fire is not None else 46.0)
    for i, s in enumerate(world.fire_sites):
        eye = world.base_station_sites[i % len(world.base_station_sites)] + [0, 0, VIEW_ALTITUDE]
        out.append(not world.line_of_sight(eye, s + [0, 0, mid], trees=False))
    return out


def draw_map(world, size_px: int = 800, pose=None) -> np.ndarray:
    """An RGB image: the world box from above (north up) with a legend and distance table on the right."""
    sc = scene_of(world)
    lo, hi = world.bounds.lo, world.bounds.hi
    # Texels of the world box in the ground texture, flipped so that north is up.
    i0, i1 = int((lo[0] - sc.x0) / TEXEL_M), int((hi[0] - sc.x0) / TEXEL_M)
    j0, j1 = int((lo[1] - sc.y0) / TEXEL_M), int((hi[1] - sc.y0) / TEXEL_M)
    tex = sc.levels[0][j0:j1 + 1, i0:i1 + 1][::-1]
    scale = size_px / max(hi[0] - lo[0], hi[1] - lo[1])
    w, h = int(round((hi[0] - lo[0]) * scale)), int(round((hi[1] - lo[1]) * scale))
    img = cv2.resize(np.ascontiguousarray(tex), (w, h), interpolation=cv2.INTER_AREA)
    # Brighter, smoothed and posterised a little: a map reads better and its PNG stays small.
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    img = (np.clip(img.astype(np.float32) * 1.35, 0, 255).astype(np.uint8) // 6) * 6
    # Contours every 10 m, darker every 50 m.
    gx, gy = np.meshgrid(lo[0] + (np.arange(w) + 0.5) / scale, hi[1] - (np.arange(h) + 0.5) / scale)
    z = world.terrain_height(gx, gy)
    for step, col, th in ((10.0, (235, 235, 215), 1), (50.0, (255, 255, 240), 1)):
        band = np.floor(z / step).astype(np.int32)
        edge = (np.diff(band, axis=0, prepend=band[:1]) != 0) | (np.diff(band, axis=1, prepend=band[:, :1]) != 0)
        a = 0.35 if step == 10 else 0.7
        img[edge] = (img[edge] * (1 - a) + np.array(col) * a).astype(np.uint8)

    def px(x, y):
        return int(round((x - lo[0]) * scale)), int(round((hi[1] - y) * scale))

    font = cv2.FONT_HERSHEY_SIMPLEX
    hidden = hidden_sites(world)
    d = world.site_distances()
    bs = world.base_station_sites
    active = world.fire.site if world.fire is not None else -1
    for i, s in enumerate(world.fire_sites):
        ref = bs[i % len(bs)]
        cv2.line(img, px(*ref[:2]), px(*s[:2]), (250, 250, 250), 1, cv2.LINE_AA)
    for k, b in enumerate(bs):
        c = px(*b[:2])
        cv2.rectangle(img, (c[0] - 8, c[1] - 8), (c[0] + 8, c[1] + 8), BASE, -1)
        cv2.rectangle(img, (c[0] - 8, c[1] - 8), (c[0] + 8, c[1] + 8), (255, 255, 255), 2)
        _label(img, f"BS{k}", (c[0] + 11, c[1] + 5), (255, 255, 255))
    for i, s in enumerate(world.fire_sites):
        c = px(*s[:2])
        col = ACTIVE if i == active else FIRE
        cv2.circle(img, c, 9, col, -1, cv2.LINE_AA)
        cv2.circle(img, c, 9, (255, 255, 255), 2, cv2.LINE_AA)
        if hidden[i]:
            cv2.circle(img, c, 14, (255, 255, 255), 1, cv2.LINE_AA)
        _label(img, str(i), (c[0] - 5 if i < 10 else c[0] - 9, c[1] + 4), (0, 0, 0), 0.4, 1)
    if pose is not None:
        c = px(pose.x, pose.y)
        yaw = np.radians(pose.yaw_deg)
        tip = (int(c[0] + 22 * np.sin(yaw)), int(c[1] - 22 * np.cos(yaw)))
        cv2.arrowedLine(img, c, tip, (255, 0, 255), 2, cv2.LINE_AA, tipLength=0.35)
        cv2.circle(img, c, 5, (255, 0, 255), -1, cv2.LINE_AA)
    # Scale bar: 100 m.
    x0, y0 = 16, h - 18
    cv2.line(img, (x0, y0), (x0 + int(100 * scale), y0), (255, 255, 255), 3)
    _label(img, "100 m", (x0, y0 - 8), (255, 255, 255))
    _label(img, "N", (w - 24, 26), (255, 255, 255), 0.7, 2)
    cv2.arrowedLine(img, (w - 18, 60), (w - 18, 34), (255, 255, 255), 2, tipLength=0.4)

    panel = np.full((h, 300, 3), 248, np.uint8)
    y = 28
    cv2.putText(panel, "fire site   to BS0   to BS1", (12, y), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    y += 8
    for i in range(len(world.fire_sites)):
        y += 22
        flag = "  hidden" if hidden[i] else ""
        mark = "*" if i == active else " "
        text = f"{mark}{i:>2}       {d[i, 0]:6.0f} m" + (f"  {d[i, 1]:6.0f} m" if d.shape[1] > 1 else "")
        cv2.putText(panel, text + flag, (12, y), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    y += 36
    for line in (f"distances {d.min():.0f}..{d.max():.0f} m",
                 f"world {hi[0]:.0f} x {hi[1]:.0f} x {hi[2]:.0f} m, seed {world.seed}",
                 f"terrain {world.terrain.h_min:.0f}..{world.terrain.h_max:.0f} m, {len(world.forest)} trees",
                 "hidden: ridge between the site and",
                 f"  its base station (i mod {len(bs)}) at {VIEW_ALTITUDE:.0f} m up",
                 "* / yellow: this mission's fire",
                 "lines: site to its base station",
                 "contours: 10 m, 50 m"):
        cv2.putText(panel, line, (12, y), font, 0.45, (40, 40, 40), 1, cv2.LINE_AA)
        y += 20
    return np.hstack([img, panel])


def _label(img, text, org, colour, scale=0.5, thick=1):
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thick, cv2.LINE_AA)
