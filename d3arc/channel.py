"""The 2.4 GHz robot-to-RC channel of the paper's appendix, with the power-control reading of
docs/design.md#transmit-power-control.

Link budget for a robot at distance ``d`` from its receiver (all powers in dBm, losses in dB):

    L0      = 20 log10(d0) + 20 log10(f) + 20 log10(4 pi / c)        free-space loss at d0
    PL(d)   = L0 + 10 e log10(d / d0)                                 mean path loss (d clamped to >= d0)
    X       ~ N(0, sigma^2)                                           shadow fading, one draw per robot per timestep
    p       = clip(tp + PL(d) + X, p_min, p_max)                      transmit power
    Pr      = p - PL(d) - X                                           received power
    N       = N0 + 10 log10(b)                                        noise power in the bandwidth b
    SNR     = Pr - N                                                  (dB)
    SE      = clip(log2(1 + 10^(SNR/10)), se_min, se_max)             spectral efficiency, bit/s/Hz
    rate    = b * SE                                                  bit/s

Why ``tp + PL + X``: the appendix writes ``p = tp + L0``, which pins p at its 14 dBm floor for every
distance. The paper's text says the power is chosen "with respect to a target received signal
strength", i.e. closed-loop power control: the transmitter raises its power until the receiver sees
``tp``, and the receiver sees the *whole* loss, shadowing included. So inside the power range the
received power is exactly ``tp`` and SNR does not depend on distance (only on b); near the RC the
14 dBm floor makes the signal stronger than needed, far away the 33 dBm ceiling lets it fade.
With the paper's values (f = 2.4 GHz, e = 3.8, tp = -80 dBm): L0 = 40.05 dB, power control is in range
for PL in [94, 113] dB, i.e. 26 m < d < 83 m without shadowing.

Per-timestep draws are a pure function of (seed, robot, timestep), so every process that needs them
(the agent filling its readiness report, the link shaper charging a transfer) gets the same numbers
without talking to each other.

``python -m d3arc.channel --distance D [--bandwidth B] [--shadowing DB] --json`` prints one budget;
``--plot out.png`` draws rate and window transmission time against distance.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass

import numpy as np

from d3arc.config import Config
from d3arc.config.schema import NetworkConfig, SensingConfig

SPEED_OF_LIGHT_M_S = 299_792_458.0

# Separates the per-timestep channel draws from any other stream a mission seeds with the same seed.
_DRAW_STREAM = 0xC4A11E1


@dataclass(frozen=True)
class LinkBudget:
    distance_m: float
    bandwidth_hz: float
    shadowing_db: float
    path_loss_db: float
    tx_power_dbm: float
    rx_power_dbm: float
    noise_dbm: float
    snr_db: float
    spectral_efficiency: float
    rate_bps: float
    window_transmission_s: float

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ChannelDraw:
    """The channel resources of one robot for one timestep."""

    bandwidth_hz: float
    shadowing_db: float


def reference_loss_db(net: NetworkConfig) -> float:
    """L0, the free-space loss at the reference distance d0."""
    return (20.0 * math.log10(net.reference_distance_m) + 20.0 * math.log10(net.carrier_hz)
            + 20.0 * math.log10(4.0 * math.pi / SPEED_OF_LIGHT_M_S))


def path_loss_db(net: NetworkConfig, distance_m: float) -> float:
    """Mean path loss PL(d); closer than d0 the far-field model does not hold, so d is clamped to d0."""
    d = max(float(distance_m), net.reference_distance_m)
    return reference_loss_db(net) + 10.0 * net.path_loss_exponent * math.log10(d / net.reference_distance_m)


def window_bits(sensing: SensingConfig) -> float:
    """Bits charged for one sensing window: I_camera * s frames of w_camera bytes (33 x 519 KB)."""
    frames = round(sensing.camera_fps * sensing.sensing_period_s)
    return frames * sensing.frame_size_bytes * 8.0


class ChannelModel:
    """The channel of one mission: link budgets and the seeded per-robot-per-timestep draws."""

    def __init__(self, network: NetworkConfig | None = None, sensing: SensingConfig | None = None,
                 seed: int = 0):
        cfg = Config()
        self.net = network or cfg.network
        self.sensing = sensing or cfg.sensing
        self.seed = int(seed)

    @classmethod
    def from_config(cls, cfg: Config) -> "ChannelModel":
        return cls(cfg.network, cfg.sensing, cfg.mission.seed)

    def nominal_bandwidth_hz(self) -> float:
        """The bandwidth used when none is given and none is drawn: the fixed one, else mid-range."""
        if self.net.bandwidth_fixed_hz > 0:
            return self.net.bandwidth_fixed_hz
        return 0.5 * (self.net.bandwidth_min_hz + self.net.bandwidth_max_hz)

    def draw(self, robot: int, timestep: int) -> ChannelDraw:
        """Bandwidth ~ U[b_min, b_max] (unless fixed) and shadowing ~ N(0, sigma) for (robot, timestep)."""
        rng = np.random.Generator(np.random.PCG64(
            np.random.SeedSequence([self.seed, _DRAW_STREAM, int(robot), int(timestep)])))
        b = float(rng.uniform(self.net.bandwidth_min_hz, self.net.bandwidth_max_hz))
        x = float(rng.normal(0.0, self.net.shadow_fading_db)) if self.net.shadow_fading_db > 0 else 0.0
        if self.net.bandwidth_fixed_hz > 0:
            b = self.net.bandwidth_fixed_hz
        return ChannelDraw(bandwidth_hz=b, shadowing_db=x)

    def budget(self, distance_m: float, bandwidth_hz: float | None = None,
               shadowing_db: float = 0.0, payload_bits: float | None = None) -> LinkBudget:
        """The link budget at ``distance_m`` (see the module docstring for every step)."""
        net = self.net
        b = float(bandwidth_hz) if bandwidth_hz is not None else self.nominal_bandwidth_hz()
        if b <= 0:
            raise ValueError(f"bandwidth must be positive, got {b}")
        pl = path_loss_db(net, distance_m)
        x = float(shadowing_db)
        p = min(max(net.target_signal_dbm + pl + x, net.tx_power_min_dbm), net.tx_power_max_dbm)
        pr = p - pl - x
        noise = net.noise_density_dbm_hz + 10.0 * math.log10(b)
        snr = pr - noise
        se = min(max(math.log2(1.0 + 10.0 ** (snr / 10.0)), net.se_min), net.se_max)
        rate = b * se
        bits = window_bits(self.sensing) if payload_bits is None else float(payload_bits)
        return LinkBudget(distance_m=float(distance_m), bandwidth_hz=b, shadowing_db=x, path_loss_db=pl,
                          tx_power_dbm=p, rx_power_dbm=pr, noise_dbm=noise, snr_db=snr,
                          spectral_efficiency=se, rate_bps=rate,
                          window_transmission_s=bits / rate if rate > 0 else math.inf)

    def rate_bps(self, distance_m: float, draw: ChannelDraw) -> float:
        return self.budget(distance_m, draw.bandwidth_hz, draw.shadowing_db).rate_bps

    def transmission_s(self, nbytes: int, distance_m: float, draw: ChannelDraw) -> float:
        """T_transmission of ``nbytes`` at the rate of ``draw`` and ``distance_m``."""
        rate = self.rate_bps(distance_m, draw)
        return nbytes * 8.0 / rate if rate > 0 else math.inf


def _plot(model: ChannelModel, path: str, bandwidth_hz: float | None, shadowing_db: float,
          d_max: float = 400.0) -> None:
    # OpenCV is already a dependency; two line charts do not justify pulling in matplotlib.
    import cv2

    ds = np.linspace(1.0, d_max, 400)
    budgets = [model.budget(float(d), bandwidth_hz, shadowing_db) for d in ds]
    panels = [("rate, Mbit/s", np.array([b.rate_bps / 1e6 for b in budgets]), (200, 80, 20)),
              ("window transmission time, s, 33 x 519 KB",
               np.array([b.window_transmission_s for b in budgets]), (20, 60, 200))]
    w, h, margin = 900, 320, 60
    img = np.full((h * len(panels), w, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for i, (label, ys, colour) in enumerate(panels):
        top = i * h
        x0, x1, y0, y1 = margin, w - 20, top + h - 40, top + 30
        y_hi = float(np.nanmax(ys[np.isfinite(ys)])) * 1.05
        cv2.rectangle(img, (x0, y1), (x1, y0), (0, 0, 0), 1)
        for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
            yy = int(y0 + (y1 - y0) * frac)
            cv2.line(img, (x0, yy), (x1, yy), (225, 225, 225), 1)
            cv2.putText(img, f"{y_hi * frac:.1f}", (4, yy + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        for dm in range(0, int(d_max) + 1, 50):
            xx = int(x0 + (x1 - x0) * dm / d_max)
            cv2.line(img, (xx, y0), (xx, y0 + 4), (0, 0, 0), 1)
            cv2.putText(img, f"{dm}", (xx - 10, y0 + 18), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        pts = np.stack([x0 + (x1 - x0) * ds / d_max, y0 + (y1 - y0) * np.minimum(ys, y_hi) / y_hi], axis=1)
        cv2.polylines(img, [pts.astype(np.int32).reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        b_txt = f"b = {budgets[0].bandwidth_hz / 1e6:.1f} MHz, shadowing {shadowing_db:+.1f} dB"
        cv2.putText(img, f"{label}  -  against distance, m  -  {b_txt}", (x0, top + 20), font, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)
    if not cv2.imwrite(path, img):
        raise OSError(f"could not write {path}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m d3arc.channel", description=__doc__.split("\n")[0])
    ap.add_argument("--distance", type=float, help="robot-to-RC distance in metres")
    ap.add_argument("--bandwidth", type=float, default=None,
                    help="bandwidth in Hz (default: the scenario's fixed one, else mid-range 22.5 MHz)")
    ap.add_argument("--shadowing", type=float, default=0.0, help="shadow-fading draw X in dB (extra loss)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--plot", metavar="PNG", help="draw rate and window time against distance")
    ap.add_argument("--scenario", "--config", dest="config", metavar="FILE",
                    help="scenario TOML file (default: the paper's values)")
    args = ap.parse_args(argv)
    if args.distance is None and not args.plot:
        ap.error("give --distance and/or --plot")
    if args.config:
        from d3arc.config import load
        cfg = load(args.config)
    else:
        cfg = Config()
    model = ChannelModel.from_config(cfg)
    if args.distance is not None:
        if args.distance < 0:
            ap.error("--distance must be >= 0")
        b = model.budget(args.distance, args.bandwidth, args.shadowing)
        if args.json:
            print(json.dumps(b.to_dict()))
        else:
            for k, v in b.to_dict().items():
                print(f"{k:24s} {v:.6g}")
    if args.plot:
        _plot(model, args.plot, args.bandwidth, args.shadowing)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
