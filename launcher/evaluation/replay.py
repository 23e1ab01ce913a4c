"""``d3arc replay``: one mission drawn on the top-down map from its own records, no re-simulation.

Sources, all in the mission's folder: ``scenario.toml`` (the world: terrain, forest, base station and
the fire with its smoke, all functions of the seeds and of simulated time, ``flight_sim.world``),
``mission.jsonl`` (the RC's log: every readiness report with the robot's pose, decision, SCS and the
durations of its task, commands, timesteps with eta_k, calls for aid, offloaded windows, lost robots)
and ``summary.json`` (the outcome, when it is there).

What the records say and what the replay draws from it:

- A robot's track is its reported poses. Between two reports r_{i-1} and r_i the robot moved for
  r_i's ``motion_s`` from r_{i-1}'s pose to r_i's, then sensed (``sensing_s``), computed
  (``computation_s``) or transmitted (``transmission_s``) at r_i's pose, and reported at r_i's ``t``
  (the four add up to the gap between the reports). The replay moves it in a straight line over the
  movement and holds it for the rest: the path actually flown is only in the vehicles' tlogs.
  After its last report a robot is held where it reported.
- The camera footprint: the view of the camera from the robot's pose (heading, gimbal tilt, the
  camera's horizontal field of view and aspect) on the ground level under the robot, cut at
  ``FOOTPRINT_RANGE_M``; filled while the robot senses.
- The coverage regions as the RC classified them: the RC's region history replayed from the reports
  (``d3arc.decision.coverage.RegionHistory``), each map cell drawn in the most informative class of its
  cubes (promising, else uninformative; unexplored cells are left clear).
- Calls for aid: a ring of radius delta_CFA around the call's position when it is made, a mark there
  after; a robot whose task ran in a call-for-aid (its report's ``in_cfa``) is joined to the latest
  call of another robot made before that task began.
- Offloads: a line from the robot to the base station while it transmits a window.
- The cooperative confidence eta_k of the latest timestep, with its history, and the mission clock
  (mission time from t_1, the first timestep's start).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# Where a view above or near the horizon is cut: about the farthest a fire site is from a base station.
FOOTPRINT_RANGE_M = 250.0
CFA_RING_S = 8.0            # how long a new call's delta_CFA ring is drawn
DETECTION_FLASH_S = 2.0     # how long the base station is marked after an offloaded window's result
MARGIN_M = 35.0
# A GIF's colours: the quantised ones, and one palette index for "as in the frame before".
GIF_COLOURS = 127
UNCHANGED = 255
MIN_VIEW_M = 160.0
ROBOT_COLOURS = ((0, 200, 255), (255, 80, 200), (120, 255, 90), (255, 240, 60), (170, 120, 255),
                 (255, 150, 60), (80, 255, 230), (255, 255, 255))
PROMISING = (255, 170, 30)
UNINFORMATIVE = (90, 110, 160)
CFA = (255, 60, 255)
OFFLOAD = (60, 230, 255)
FIRE = (255, 70, 20)
PANEL_BG = (28, 30, 34)
TEXT = (235, 235, 235)
DIM = (150, 150, 150)
FLAME = (255, 220, 80)
SMOKE = (165, 165, 172)
OVERLAY_COLOURS = (*ROBOT_COLOURS, PROMISING, UNINFORMATIVE, CFA, OFFLOAD, FIRE, FLAME, SMOKE, PANEL_BG, TEXT,
                   (0, 0, 0), (40, 110, 255))


class ReplayError(RuntimeError):
    """The folder cannot be replayed (missing records) or the output cannot be written."""


@dataclass
class Phase:
    """One stretch of a robot's task: ``kind`` move / sense / compute / transmit / hold."""

    kind: str
    t0: float
    t1: float
    p0: np.ndarray
    p1: np.ndarray
    yaw0: float
    yaw1: float
    tilt0: float
    tilt1: float
    report: dict          # the report that ended this task (decision, scs, in_cfa)
    target: list | None = None   # the command's goal during a move


@dataclass
class RobotTrack:
    robot: int
    limited: bool
    phases: list[Phase] = field(default_factory=list)
    first_t: float = math.inf
    lost_t: float | None = None


def _lerp_angle(a: float, b: float, u: float) -> float:
    d = (b - a + 180.0) % 360.0 - 180.0
    return a + d * u


@dataclass
class Pose:
    position: np.ndarray
    yaw_deg: float
    tilt_deg: float
    phase: Phase | None


def pose_at(track: RobotTrack, t: float) -> Pose | None:
    """Where the robot was at ``t`` as its reports tell it (None before its first report)."""
    if t < track.first_t or not track.phases:
        return None
    current = track.phases[0]
    for ph in track.phases:
        if ph.t0 > t:
            break
        current = ph
    if t < current.t1:
        u = (t - current.t0) / (current.t1 - current.t0)
        return Pose(current.p0 + (current.p1 - current.p0) * u, _lerp_angle(current.yaw0, current.yaw1, u),
                    current.tilt0 + (current.tilt1 - current.tilt0) * u, current)
    # Past the stretch's end (after its last report, or in a gap the durations leave): where it got to.
    return Pose(current.p1, current.yaw1, current.tilt1, None)


def build_tracks(records: list[dict]) -> dict[int, RobotTrack]:
    start = next((r for r in records if r["type"] == "mission_start"), {})
    limited = set(start.get("limited", []))
    tracks = {r: RobotTrack(r, r in limited) for r in range(int(start.get("robots", 0)))}
    last: dict[int, dict] = {}
    command: dict[int, dict] = {}
    for rec in records:
        kind = rec["type"]
        if kind == "command":
            command[rec["robot"]] = rec
        elif kind == "robot_lost" and rec.get("robot") in tracks:
            tracks[rec["robot"]].lost_t = rec["t"]
        elif kind == "report":
            tr = tracks.setdefault(rec["robot"], RobotTrack(rec["robot"], rec["robot"] in limited))
            prev = last.get(rec["robot"])
            p1 = np.asarray(rec["position"], float)
            if prev is None:
                tr.first_t = rec["t"]
                tr.phases.append(Phase("hold", rec["t"], rec["t"], p1, p1, rec["yaw_deg"], rec["yaw_deg"],
                                       rec["tilt_deg"], rec["tilt_deg"], rec))
            else:
                p0 = np.asarray(prev["position"], float)
                t = prev["t"]
                cmd = command.get(rec["robot"])
                target = cmd.get("target") if cmd is not None and cmd["t"] >= prev["t"] - 1e-6 else None
                tr.phases.append(Phase("move", t, t + rec["motion_s"], p0, p1, prev["yaw_deg"], rec["yaw_deg"],
                                       prev["tilt_deg"], rec["tilt_deg"], rec, target))
                t += rec["motion_s"]
                for part, seconds in (("sense", rec["sensing_s"]), ("compute", rec["computation_s"]),
                                      ("transmit", rec["transmission_s"])):
                    if seconds > 0:
                        tr.phases.append(Phase(part, t, t + seconds, p1, p1, rec["yaw_deg"], rec["yaw_deg"],
                                               rec["tilt_deg"], rec["tilt_deg"], rec))
                        t += seconds
            last[rec["robot"]] = rec
    return tracks


def footprint(position, yaw_deg: float, tilt_deg: float, ground_z: float, hfov_deg: float, aspect: float,
              max_range_m: float = FOOTPRINT_RANGE_M) -> np.ndarray:
    """The camera's view on the level ``ground_z``: 4 (x, y) corners, each ray cut at ``max_range_m``
    (horizontally) where it meets the ground farther away or not at all. Yaw is the NED heading, tilt
    below the horizon."""
    p = np.asarray(position, float)
    yaw, tilt = math.radians(yaw_deg), math.radians(tilt_deg)
    fwd = np.array([math.sin(yaw) * math.cos(tilt), math.cos(yaw) * math.cos(tilt), -math.sin(tilt)])
    right = np.array([math.cos(yaw), -math.sin(yaw), 0.0])
    up = np.cross(right, fwd)
    th = math.tan(math.radians(hfov_deg) / 2.0)
    tv = th / aspect
    corners = []
    for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        d = fwd + a * th * right + b * tv * up
        horizontal = math.hypot(d[0], d[1])
        reach = None
        if d[2] < -1e-9:
            s = (ground_z - p[2]) / d[2]
            if s >= 0:
                reach = s * horizontal
        if reach is None or reach > max_range_m:
            reach = max_range_m
        corners.append(p[:2] + (d[:2] / horizontal if horizontal > 1e-9 else np.zeros(2)) * reach)
    return np.array(corners)


class MapView:
    """World (x, y) <-> pixels of a square view of the world, north up."""

    def __init__(self, x0: float, y0: float, side_m: float, size_px: int):
        self.x0, self.y0, self.side, self.size = x0, y0, side_m, size_px
        self.scale = size_px / side_m

    def px(self, x: float, y: float) -> tuple[int, int]:
        return int(round((x - self.x0) * self.scale)), int(round((self.y0 + self.side - y) * self.scale))

    def pts(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.stack([(xy[:, 0] - self.x0) * self.scale, (self.y0 + self.side - xy[:, 1]) * self.scale],
                        axis=1).round().astype(np.int32)


def view_of(world, points: list, whole: bool) -> MapView:
    """The square that holds ``points`` (tracks, base station, fire) with a margin, inside the world."""
    lo, hi = np.asarray(world.bounds.lo[:2], float), np.asarray(world.bounds.hi[:2], float)
    if whole or not points:
        side = float(max(hi - lo))
        return MapView(lo[0], lo[1], side, 0)
    xy = np.asarray(points, float)[:, :2]
    a, b = xy.min(axis=0) - MARGIN_M, xy.max(axis=0) + MARGIN_M
    side = float(min(max(MIN_VIEW_M, *(b - a)), *(hi - lo)))
    centre = (a + b) / 2.0
    origin = np.clip(centre - side / 2.0, lo, hi - side)
    return MapView(origin[0], origin[1], side, 0)


def background(world, view: MapView) -> np.ndarray:
    """Hill-shaded terrain with 10 m contours and the forest's crowns (RGB uint8)."""
    import cv2

    n = view.size
    xs = view.x0 + (np.arange(n) + 0.5) / view.scale
    ys = view.y0 + view.side - (np.arange(n) + 0.5) / view.scale
    gx, gy = np.meshgrid(xs, ys)
    z = np.asarray(world.terrain_height(gx, gy), float)
    dzdy, dzdx = np.gradient(z, 1.0 / view.scale)
    # Light from the north-west, 45 degrees up (rows run south, so the image's dz/dy is -dz/dnorth).
    nx, ny, nz = -dzdx, dzdy, np.ones_like(z)
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    light = np.array([-1.0, 1.0, 1.4]) / np.linalg.norm([-1.0, 1.0, 1.4])
    shade = np.clip((nx * light[0] + ny * light[1] + nz * light[2]) / norm, 0, 1)
    t = (z - z.min()) / max(1e-6, z.max() - z.min())
    base = np.stack([120 + 70 * t, 140 + 40 * t, 95 + 35 * t], axis=-1)
    img = np.clip(base * (0.45 + 0.75 * shade[..., None]), 0, 255).astype(np.uint8)
    band = np.floor(z / 10.0).astype(np.int32)
    edge = (np.diff(band, axis=0, prepend=band[:1]) != 0) | (np.diff(band, axis=1, prepend=band[:, :1]) != 0)
    img[edge] = (img[edge] * 0.75 + 40).astype(np.uint8)
    f = world.forest
    inside = ((f.x > view.x0 - 8) & (f.x < view.x0 + view.side + 8) & (f.y > view.y0 - 8)
              & (f.y < view.y0 + view.side + 8))
    crowns = img.copy()
    for x, y, r in zip(f.x[inside], f.y[inside], f.crown_radius[inside]):
        cv2.circle(crowns, view.px(x, y), max(1, int(round(r * view.scale))), (34, 78, 40), -1, cv2.LINE_AA)
    return cv2.addWeighted(crowns, 0.65, img, 0.35, 0)


@dataclass
class Mission:
    folder: Path
    records: list[dict]
    config: object
    summary: dict | None

    @classmethod
    def read(cls, folder: Path) -> "Mission":
        from d3arc.config import load
        from d3arc.metrics import read_log

        folder = Path(folder)
        for name in ("mission.jsonl", "scenario.toml"):
            if not (folder / name).is_file():
                raise ReplayError(f"{folder} has no {name}: not a mission folder (DIR/missions/<id>/ of a campaign, "
                                  f"or the --out of d3arc run)")
        summary = None
        if (folder / "summary.json").is_file():
            summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        return cls(folder, read_log(folder / "mission.jsonl"), load(folder / "scenario.toml"), summary)


class Renderer:
    """Draws the mission at any mission time ``t`` (world seconds, the records' clock)."""

    def __init__(self, mission: Mission, size_px: int = 480, whole_world: bool = False):
        from flight_sim.world.world import World

        self.m = mission
        self.cfg = mission.config
        self.world = World.from_config(self.cfg)
        recs = mission.records
        self.start = next((r for r in recs if r["type"] == "mission_start"), {})
        self.end = next((r for r in recs if r["type"] == "mission_end"), None)
        self.tracks = build_tracks(recs)
        self.reports = [r for r in recs if r["type"] == "report"]
        self.timesteps = [r for r in recs if r["type"] == "timestep"]
        self.cfas = [r for r in recs if r["type"] == "cfa"]
        self.detections = [r for r in recs if r["type"] == "remote_detection"]
        # t_1: the mission clock's zero (the RC's, else the first timestep's or report's start).
        candidates = [(self.end or {}).get("t_first"), self.timesteps[0]["t_start"] if self.timesteps else None,
                      self.reports[0]["t"] if self.reports else None, 0.0]
        self.t_first = next(t for t in candidates if t is not None)
        last_t = max([r.get("t", 0.0) for r in recs] + [ts.get("t_end", 0.0) for ts in self.timesteps])
        self.t_end = self.end["t"] if self.end else last_t
        points = [r["position"] for r in self.reports] + [list(self.world.base_station)]
        if self.world.fire is not None:
            points.append(list(self.world.fire.position))
        view = view_of(self.world, points, whole_world)
        self.view = MapView(view.x0, view.y0, view.side, size_px)
        self.panel_w = max(200, int(size_px * 0.5))
        self.font = max(0.33, size_px / 1300.0)
        self.bg = background(self.world, self.view)
        self._draw_region_grid(self.bg)

    # -- layers ----------------------------------------------------------------------------------
    def _draw_region_grid(self, img) -> None:
        import cv2

        crs = self.cfg.d3arc.region_size_m
        v = self.view
        for k in range(int(v.x0 // crs), int((v.x0 + v.side) // crs) + 2):
            x = v.px(k * crs, 0)[0]
            cv2.line(img, (x, 0), (x, v.size), (225, 225, 225), 1)
        for k in range(int(v.y0 // crs), int((v.y0 + v.side) // crs) + 2):
            y = v.px(0, k * crs)[1]
            cv2.line(img, (0, y), (v.size, y), (225, 225, 225), 1)

    def _regions(self, img, t: float) -> None:
        import cv2

        from d3arc.decision.coverage import Category, RegionHistory

        history = RegionHistory(self.cfg.d3arc.region_size_m)
        for r in self.reports:
            if r["t"] <= t and r["task_k"] > 0:
                history.visit(r["position"], r["scs"])
        cells: dict[tuple[int, int], tuple[Category, float]] = {}
        for snap in history.snapshot():
            i, j, _ = snap["region"]
            cat = history.category(tuple(snap["region"]))
            best = cells.get((i, j))
            if best is None or (cat is Category.PROMISING and best[0] is not Category.PROMISING) \
                    or (cat is best[0] and snap["eta_max"] > best[1]):
                cells[(i, j)] = (cat, snap["eta_max"])
        if not cells:
            return
        layer = img.copy()
        crs = self.cfg.d3arc.region_size_m
        for (i, j), (cat, eta) in cells.items():
            a = self.view.px(i * crs, (j + 1) * crs)
            b = self.view.px((i + 1) * crs, j * crs)
            cv2.rectangle(layer, a, b, PROMISING if cat is Category.PROMISING else UNINFORMATIVE, -1)
        cv2.addWeighted(layer, 0.33, img, 0.67, 0, dst=img)
        for (i, j), (cat, eta) in cells.items():
            if cat is Category.PROMISING:
                a = self.view.px(i * crs, (j + 1) * crs)
                self._text(img, f"{eta:.2g}", (a[0] + 3, a[1] + int(14 * self.font / 0.37)), PROMISING, 0.9)

    def _fire(self, img, t: float) -> None:
        import cv2

        fire = self.world.fire
        if fire is None:
            return
        smoke = fire.smoke(t)
        layer = img.copy()
        alpha = np.zeros(img.shape[:2], np.float32)
        for c, s, o in zip(smoke.centres, smoke.sigma_h, smoke.strength):
            mask = np.zeros_like(alpha)
            cv2.circle(mask, self.view.px(c[0], c[1]), max(2, int(s * self.view.scale)), float(o), -1, cv2.LINE_AA)
            alpha = np.maximum(alpha, mask)
        layer[:] = SMOKE
        a = (0.85 * alpha)[..., None]
        img[:] = (img * (1 - a) + layer * a).astype(np.uint8)
        c = self.view.px(fire.x, fire.y)
        r = max(3, int(fire.radius * self.view.scale))
        cv2.circle(img, c, r, FIRE, -1, cv2.LINE_AA)
        cv2.circle(img, c, max(1, r // 2), FLAME, -1, cv2.LINE_AA)
        self._text(img, "fire", (c[0] + r + 3, c[1] + 4), FIRE)

    def _base_station(self, img, t: float) -> None:
        import cv2

        c = self.view.px(*self.world.base_station[:2])
        h = max(4, int(self.view.size / 80))
        cv2.rectangle(img, (c[0] - h, c[1] - h), (c[0] + h, c[1] + h), (40, 110, 255), -1)
        cv2.rectangle(img, (c[0] - h, c[1] - h), (c[0] + h, c[1] + h), (255, 255, 255), 1)
        self._text(img, "RC/BS", (c[0] + h + 3, c[1] + 4), (255, 255, 255))
        if any(0 <= t - d["t"] < DETECTION_FLASH_S for d in self.detections):
            cv2.circle(img, c, 3 * h, OFFLOAD, 2, cv2.LINE_AA)

    def _cfa(self, img, t: float) -> None:
        import cv2

        radius = self.cfg.network.cfa_radius_m * self.view.scale
        for call in self.cfas:
            if call["t"] > t:
                continue
            c = self.view.px(*call["position"][:2])
            colour = ROBOT_COLOURS[call["sender"] % len(ROBOT_COLOURS)]
            if t - call["t"] < CFA_RING_S:
                for a0 in range(0, 360, 20):
                    cv2.ellipse(img, c, (int(radius), int(radius)), 0, a0, a0 + 10, CFA, 2, cv2.LINE_AA)
            d = max(4, int(self.view.size / 70))
            cv2.drawMarker(img, c, CFA, cv2.MARKER_STAR, 2 * d, 2, cv2.LINE_AA)
            cv2.circle(img, c, d // 2, colour, -1)

    def _call_followed(self, robot: int, since: float) -> dict | None:
        calls = [c for c in self.cfas if c["sender"] != robot and c["t"] <= since + 1e-6]
        return calls[-1] if calls else None

    def _robots(self, img, t: float) -> list[tuple]:
        import cv2

        status = []
        hfov = self.cfg.sensing.camera_hfov_deg
        aspect = self.cfg.sensing.camera_width_px / self.cfg.sensing.camera_height_px
        bs = self.view.px(*self.world.base_station[:2])
        for robot, tr in sorted(self.tracks.items()):
            colour = ROBOT_COLOURS[robot % len(ROBOT_COLOURS)]
            pose = pose_at(tr, t)
            if pose is None:
                status.append((robot, colour, "not ready", None, tr.limited, False))
                continue
            lost = tr.lost_t is not None and t >= tr.lost_t
            ph = pose.phase
            ground = float(self.world.terrain_height(float(pose.position[0]), float(pose.position[1])))
            if not lost:
                corners = self.view.pts(footprint(pose.position, pose.yaw_deg, pose.tilt_deg, ground, hfov, aspect))
                sensing = ph is not None and ph.kind == "sense"
                if sensing:
                    layer = img.copy()
                    cv2.fillPoly(layer, [corners], colour)
                    cv2.addWeighted(layer, 0.25, img, 0.75, 0, dst=img)
                cv2.polylines(img, [corners], True, colour, 1, cv2.LINE_AA)
            # The track so far: every reported position, then where the robot is now.
            passed = [p.p1 for p in tr.phases if p.t1 <= t] + [pose.position]
            path = self.view.pts(np.array([p[:2] for p in passed]))
            cv2.polylines(img, [path], False, colour, 2, cv2.LINE_AA)
            c = self.view.px(*pose.position[:2])
            in_cfa = ph is not None and bool(ph.report.get("in_cfa")) and ph.kind != "hold"
            if in_cfa:
                call = self._call_followed(robot, ph.report["t"] - sum(
                    ph.report[k] for k in ("motion_s", "sensing_s", "computation_s", "transmission_s")))
                if call is not None:
                    cv2.line(img, c, self.view.px(*call["position"][:2]), CFA, 1, cv2.LINE_AA)
            if ph is not None and ph.kind == "move" and ph.target is not None:
                cv2.drawMarker(img, self.view.px(*ph.target[:2]), colour, cv2.MARKER_TILTED_CROSS, 8, 1)
            if ph is not None and ph.kind == "transmit":
                cv2.line(img, c, bs, OFFLOAD, 2, cv2.LINE_AA)
            r = max(4, int(self.view.size / 75))
            if lost:
                cv2.drawMarker(img, c, (90, 90, 90), cv2.MARKER_TILTED_CROSS, 3 * r, 3)
            else:
                tip = (int(round(c[0] + 2.6 * r * math.sin(math.radians(pose.yaw_deg)))),
                       int(round(c[1] - 2.6 * r * math.cos(math.radians(pose.yaw_deg)))))
                cv2.arrowedLine(img, c, tip, (255, 255, 255), 2, cv2.LINE_AA, tipLength=0.4)
                cv2.circle(img, c, r, colour, -1, cv2.LINE_AA)
                cv2.circle(img, c, r, CFA if in_cfa else (0, 0, 0), 2 if in_cfa else 1, cv2.LINE_AA)
            self._text(img, f"R{robot}", (c[0] + r + 2, c[1] - r), colour)
            what = "lost" if lost else _phase_text(ph)
            # The SCS the robot has reported by now (the task under way reports its own at its end).
            known = [r["scs"] for r in self.reports if r["robot"] == robot and r["task_k"] > 0 and r["t"] <= t]
            status.append((robot, colour, what, known[-1] if known else None, tr.limited, in_cfa))
        return status

    # -- the frame -------------------------------------------------------------------------------
    def frame(self, t: float) -> np.ndarray:
        img = self.bg.copy()
        self._regions(img, t)
        self._fire(img, t)
        self._base_station(img, t)
        self._cfa(img, t)
        status = self._robots(img, t)
        return np.hstack([img, self._panel(t, status)])

    def _eta_at(self, t: float) -> float | None:
        now = [ts for ts in self.timesteps if ts["t_start"] <= t]
        return now[-1]["eta_k"] if now else None

    def _panel(self, t: float, status: list[tuple]) -> np.ndarray:
        import cv2

        h, w = self.view.size, self.panel_w
        p = np.zeros((h, w, 3), np.uint8)
        p[:] = PANEL_BG
        line = int(18 * self.font / 0.37)
        y = line
        strategy = str(self.start.get("strategy", "?")).upper()
        self._text(p, f"{strategy}  seed {self.start.get('seed', '?')}", (8, y), TEXT)
        y += line
        limit = self.start.get("time_limit_s")
        clock = max(0.0, t - self.t_first)
        self._text(p, f"t = {clock:5.1f} s" + (f" of {limit:.0f} s" if limit else ""), (8, y), TEXT, 1.15)
        y += line
        eta = self._eta_at(t)
        eta_min = self.start.get("eta_min", 0.75)
        self._text(p, f"eta_k = {eta:.2f}" if eta is not None else "eta_k = -", (8, y),
                   PROMISING if eta is not None and eta >= eta_min else TEXT)
        y += int(line * 0.4)
        # eta_k over the mission so far, with eta_min.
        gh, gx0, gx1 = int(h * 0.16), 8, w - 8
        g0 = y + gh
        span = max(1e-6, self.t_end - self.t_first)
        cv2.rectangle(p, (gx0, y), (gx1, g0), (60, 62, 68), 1)
        ymin = int(g0 - eta_min * gh)
        cv2.line(p, (gx0, ymin), (gx1, ymin), (120, 90, 40), 1)
        pts = [(int(gx0 + (ts["t_start"] - self.t_first) / span * (gx1 - gx0)), int(g0 - ts["eta_k"] * gh))
               for ts in self.timesteps if ts["t_start"] <= t]
        if len(pts) > 1:
            cv2.polylines(p, [np.array(pts, np.int32)], False, PROMISING, 1, cv2.LINE_AA)
        cx = int(gx0 + min(1.0, clock / span) * (gx1 - gx0))
        cv2.line(p, (cx, y), (cx, g0), DIM, 1)
        y = g0 + line
        for robot, colour, what, scs, limited, in_cfa in status:
            cv2.circle(p, (14, y - 4), 5, colour, -1, cv2.LINE_AA)
            tail = f"  SCS {scs:.2f}" if scs is not None else ""
            self._text(p, f"R{robot} {what}{tail}", (24, y), TEXT)
            y += int(line * 0.8)
            flags = [f for f, on in (("limited", limited), ("in CFA", in_cfa)) if on]
            if flags:
                self._text(p, "   " + ", ".join(flags), (24, y), CFA if in_cfa else DIM, 0.9)
                y += int(line * 0.8)
        y += int(line * 0.3)
        for text, colour in self._events(t)[-4:]:
            if y > h - 2 * line:
                break
            self._text(p, text, (8, y), colour, 0.9)
            y += int(line * 0.8)
        if self.end is not None and t >= self.t_end - 1e-6:
            outcome = "SUCCESS" if self.end.get("success") else self.end.get("reason", "ended").replace("_", " ")
            by = self.end.get("completed_by")
            fp = (self.m.summary or {}).get("false_positive")
            text = outcome + (f" by R{by}" if by is not None else "") + (" (false positive)" if fp else "")
            self._text(p, text, (8, h - line // 2), PROMISING if self.end.get("success") else (255, 120, 120), 1.1)
        return p

    def _events(self, t: float) -> list[tuple[str, tuple]]:
        out = []
        for c in self.cfas:
            if c["t"] <= t:
                out.append((c["t"], f"{c['t'] - self.t_first:5.1f} s R{c['sender']} calls for aid ({c['confidence']:.2f})",
                            CFA))
        for d in self.detections:
            if d["t"] <= t:
                out.append((d["t"], f"{d['t'] - self.t_first:5.1f} s RC: R{d['robot']}'s window {d['scs']:.2f}",
                            OFFLOAD))
        for robot, tr in self.tracks.items():
            if tr.lost_t is not None and tr.lost_t <= t:
                out.append((tr.lost_t, f"{tr.lost_t - self.t_first:5.1f} s R{robot} lost", (255, 120, 120)))
        return [(text, colour) for _, text, colour in sorted(out, key=lambda e: e[0])]

    def _text(self, img, text, org, colour, scale: float = 1.0) -> None:
        import cv2

        s = self.font * scale
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, s, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, s, colour, 1, cv2.LINE_AA)


def _phase_text(ph: Phase | None) -> str:
    if ph is None or ph.kind == "hold":
        return "holding"
    decision = ph.report.get("decision", "")
    return {"move": "moving", "sense": "sensing", "compute": f"{decision} CNN" if decision else "computing",
            "transmit": "offloading"}[ph.kind]


def frame_times(renderer: Renderer, frames: int) -> list[float]:
    """``frames`` instants from t_1 to the mission's end, evenly spaced."""
    t0, t1 = renderer.t_first, renderer.t_end
    if frames <= 1 or t1 <= t0:
        return [t1]
    return [t0 + (t1 - t0) * i / (frames - 1) for i in range(frames)]


def render(folder: Path, out: Path, *, frames: int = 120, size_px: int = 480, fps: float = 10.0,
           whole_world: bool = False, hold_s: float = 2.0) -> int:
    """Write the replay to ``out`` (.gif, or .mp4 through ffmpeg); returns the frame count."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ReplayError(f"{out}: write a .gif (or an .mp4 where ffmpeg is installed)")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ReplayError(f"{out}: an .mp4 needs ffmpeg, which is not on PATH; install it, or write a GIF "
                          f"(-o {out.with_suffix('.gif').name})")
    renderer = Renderer(Mission.read(folder), size_px=size_px, whole_world=whole_world)
    images = [renderer.frame(t) for t in frame_times(renderer, frames)]
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        write_gif(images, out, fps, hold_s)
    else:
        write_mp4(images, out, fps, hold_s)
    return len(images)


def write_gif(images: list[np.ndarray], out: Path, fps: float, hold_s: float) -> None:
    """One palette for every frame (the map stays and the overlays share colours), and each frame after
    the first stores only the pixels that changed, the rest transparent: the forest's texture, which
    compresses badly, is stored once."""
    from PIL import Image

    # The overlays' colours cover few pixels: a swatch of each, as large as a frame's row band, keeps
    # them out of the median cut's merges.
    swatch = np.repeat(np.array(OVERLAY_COLOURS, np.uint8)[:, None, :], images[0].shape[1], axis=1)
    swatch = np.repeat(swatch, max(1, images[0].shape[0] // 8), axis=0)
    sample = np.vstack([images[0], images[len(images) // 2], images[-1], swatch])
    palette = Image.fromarray(sample).quantize(colors=GIF_COLOURS, method=Image.Quantize.MEDIANCUT).getpalette()
    palette = (palette + [0] * 768)[:768]
    reference = Image.new("P", (1, 1))
    reference.putpalette(palette)
    frames, previous = [], None
    for im in images:
        idx = np.asarray(Image.fromarray(im).quantize(palette=reference, dither=Image.Dither.NONE))
        stored = idx.copy()
        if previous is not None:
            stored[idx == previous] = UNCHANGED
        previous = idx
        frame = Image.fromarray(stored, "P")
        frame.putpalette(palette)
        frames.append(frame)
    step_ms = int(round(1000.0 / fps))
    durations = [step_ms] * (len(frames) - 1) + [step_ms + int(hold_s * 1000)]
    frames[0].save(out, save_all=True, append_images=frames[1:], duration=durations, loop=0, optimize=False,
                   disposal=1, transparency=UNCHANGED)


def write_mp4(images: list[np.ndarray], out: Path, fps: float, hold_s: float) -> None:
    h, w = images[0].shape[:2]
    hold = [images[-1]] * int(round(hold_s * fps))
    proc = subprocess.Popen(["ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                             "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                             "-pix_fmt", "yuv420p", "-movflags", "+faststart", str(out)],
                            stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    for im in images + hold:
        proc.stdin.write(np.ascontiguousarray(im, np.uint8).tobytes())
    _, err = proc.communicate()
    if proc.returncode != 0:
        raise ReplayError(f"ffmpeg failed writing {out}: {err.decode(errors='replace').strip()}")
