"""Placement of the base-station and fire sites on a generated terrain (the paper's 2 and 14).

Fire site i lies at a target distance from its reference base station (i mod n_bs); the targets span
d_min..d_max evenly (18..275 m in the paper), and every site stays within d_min..d_max of every base
station so the range holds whichever base station a mission draws. Some sites are chosen behind a
ridge as seen from their base station at take-off altitude, as the paper's "distant and obscured".
"""

from __future__ import annotations

import numpy as np

HIDDEN_EVERY = 3      # sites 2, 5, 8, 11, ... are placed behind terrain from their base station
VIEW_ALTITUDE = 20.0  # m above the base station's ground: the mission's default take-off altitude


def terrain_clear(terrain, p, q, step: float = 1.0) -> bool:
    p, q = np.asarray(p, float), np.asarray(q, float)
    n = max(2, int(np.linalg.norm(q - p) / step) + 1)
    s = np.linspace(0.0, 1.0, n)[1:-1]
    pts = p[None] + s[:, None] * (q - p)[None]
    return bool(np.all(pts[:, 2] > terrain.height(pts[:, 0], pts[:, 1])))


def _slope(terrain, x, y, r=4.0):
    return np.hypot(terrain.height(x + r, y) - terrain.height(x - r, y),
                    terrain.height(x, y + r) - terrain.height(x, y - r)) / (2 * r)


def place_base_stations(terrain, seed: int, size_x: float, size_y: float, n: int) -> np.ndarray:
    rng = np.random.default_rng([seed, 41])
    gx, gy = np.meshgrid(np.arange(0.32, 0.68, 0.02) * size_x, np.arange(0.32, 0.68, 0.02) * size_y)
    x, y = gx.ravel(), gy.ravel()
    h = terrain.height(x, y)
    rel = (h - h.min()) / max(np.ptp(h), 1e-6)
    # Valleys with gentle ground: a station, a landing pad, room for the robots to take off.
    score = rel + 2.5 * _slope(terrain, x, y, 6.0) + 0.15 * rng.random(x.shape)
    chosen = [int(np.argmin(score))]
    while len(chosen) < n:
        d = np.min([np.hypot(x - x[c], y - y[c]) for c in chosen], axis=0)
        d0 = np.hypot(x - x[chosen[0]], y - y[chosen[0]])
        ok = (d >= 90.0) & (d0 <= 170.0)
        if not ok.any():
            ok = d >= 30.0
        chosen.append(int(np.argmin(np.where(ok, score, np.inf))))
    return np.array([[x[c], y[c], terrain.height(x[c], y[c])] for c in chosen])


def place_fire_sites(terrain, seed: int, size_x: float, size_y: float, bs: np.ndarray, n: int,
                     d_min: float = 18.0, d_max: float = 275.0, fire_mid_height: float = 11.5) -> np.ndarray:
    rng = np.random.default_rng([seed, 43])
    targets = np.linspace(d_min, d_max, n) if n > 1 else np.array([d_min])
    sites: list[np.ndarray] = []
    angles = np.linspace(0, 2 * np.pi, 720, endpoint=False) + rng.random() * np.pi
    for i, d in enumerate(targets):
        ref = bs[i % len(bs)]
        x = ref[0] + d * np.cos(angles)
        y = ref[1] + d * np.sin(angles)
        ok = (x >= 15) & (x <= size_x - 15) & (y >= 15) & (y <= size_y - 15)
        for b in bs:
            db = np.hypot(x - b[0], y - b[1])
            ok &= (db >= d_min - 1e-6) & (db <= d_max + 1e-6)
        ok &= _slope(terrain, x, y) < 0.75
        if not ok.any():
            raise RuntimeError(f"no place for fire site {i} at {d:.0f} m from base station {i % len(bs)}")
        spread = np.full(x.shape, 1e3)
        for s in sites:
            spread = np.minimum(spread, np.hypot(x - s[0], y - s[1]))
        cand = np.nonzero(ok)[0]
        want_hidden = i % HIDDEN_EVERY == HIDDEN_EVERY - 1 and d > 60
        eye = np.array([ref[0], ref[1], ref[2] + VIEW_ALTITUDE])
        # Evaluate the most spread-out candidates first; take the first with the wanted visibility.
        order = cand[np.argsort(-(spread[cand] + 5 * rng.random(cand.size)))]
        pick = None
        for c in order[:120]:
            target = np.array([x[c], y[c], terrain.height(x[c], y[c]) + fire_mid_height])
            if terrain_clear(terrain, eye, target) != want_hidden and spread[c] >= 25:
                pick = c
                break
        if pick is None:
            pick = order[0]
        sites.append(np.array([x[pick], y[pick], terrain.height(x[pick], y[pick])]))
    return np.array(sites)
