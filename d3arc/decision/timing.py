"""The paper's time model: movement, onboard computation and transmission of one sensing window.

Durations are modelled (docs/design.md#modelled-and-measured-durations), never measured on this machine. Every function returns
seconds of the mission clock.
"""

from __future__ import annotations

import math

from d3arc.config import Config

GIGA = 1e9


def frames_per_window(fps_hz: float, sensing_period_s: float) -> int:
    """N(I, s): samples one camera collects in a sensing period (11 FPS x 3 s = 33)."""
    return int(round(fps_hz * sensing_period_s))


def computation_time_s(frames: int, gflops_per_frame: float, flops_per_cycle: float, cores: int,
                       cpu_freq_hz: float) -> float:
    """T_computation = N * alpha / (c * n_cpu * f), alpha in GFLOP per frame, f in Hz."""
    if cpu_freq_hz <= 0 or cores <= 0 or flops_per_cycle <= 0:
        raise ValueError("CPU frequency, cores and FLOPs per cycle must be positive")
    return frames * gflops_per_frame * GIGA / (flops_per_cycle * cores * cpu_freq_hz)


def transmission_time_s(frames: int, frame_bytes: int, rate_bps: float) -> float:
    """T_transmission = N * w / d, w in bytes per frame, d in bit/s; no rate means the window never arrives."""
    if rate_bps <= 0:
        return math.inf
    return frames * frame_bytes * 8.0 / rate_bps


def movement_time_s(dx_m: float, dy_m: float, dz_m: float, horizontal_speed_m_s: float,
                    vertical_speed_m_s: float, hover_s: float = 0.0, speed_factor: float = 1.0) -> float:
    """t_{k,r} = sum over {hovering, horizontal, vertical} of distance / speed.

    Horizontal and vertical legs are charged one after the other, as the paper sums them; ``hover_s`` is
    the time spent holding position (settling, a suppressed move); ``speed_factor`` is fv_CFA during a
    call-for-aid.
    """
    if speed_factor <= 0:
        raise ValueError("speed_factor must be positive")
    horizontal = math.hypot(dx_m, dy_m) / (horizontal_speed_m_s * speed_factor)
    vertical = abs(dz_m) / (vertical_speed_m_s * speed_factor)
    return hover_s + horizontal + vertical


def model_gflops(config: Config, model: str) -> float:
    """alpha of an onboard model from the scenario (paper GFLOPs unless the scenario changes them)."""
    if model == "full":
        return config.cv.full_gflops
    if model == "quantized":
        return config.cv.quantized_gflops
    raise ValueError(f"unknown model {model!r}; expected 'full' or 'quantized'")


def sensing_period_s(config: Config, in_cfa: bool = False) -> float:
    """s, divided by fv_CFA while the robot takes part in a call-for-aid."""
    s = config.sensing.sensing_period_s
    return s / config.d3arc.cfa_factor if in_cfa else s


def window_frames(config: Config, in_cfa: bool = False) -> int:
    return frames_per_window(config.sensing.camera_fps, sensing_period_s(config, in_cfa))


def window_computation_time_s(config: Config, model: str, cpu_freq_hz: float, in_cfa: bool = False) -> float:
    """T_computation of one window with this scenario's hardware."""
    c = config.compute
    return computation_time_s(window_frames(config, in_cfa), model_gflops(config, model), c.flops_per_cycle,
                              c.cpu_cores, cpu_freq_hz)


def window_transmission_time_s(config: Config, rate_bps: float, in_cfa: bool = False,
                               frame_bytes: int | None = None) -> float:
    """T_transmission of one window; ``frame_bytes`` replaces the nominal 519 KB when the scenario charges
    the encoded size of the frames that actually travel (``sensing.charge_encoded_size``)."""
    w = config.sensing.frame_size_bytes if frame_bytes is None else frame_bytes
    return transmission_time_s(window_frames(config, in_cfa), w, rate_bps)


def command_movement_time_s(config: Config, dx_m: float, dy_m: float, dz_m: float, in_cfa: bool = False,
                            hover_s: float = 0.0) -> float:
    p = config.physical
    return movement_time_s(dx_m, dy_m, dz_m, p.speed_m_s, p.vertical_speed_m_s, hover_s,
                           config.d3arc.cfa_factor if in_cfa else 1.0)
