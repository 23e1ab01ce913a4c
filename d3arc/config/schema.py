"""The scenario configuration: every parameter of the paper's tables, typed, bounded and described.

Each section is a frozen dataclass; each field carries its unit, its valid range and a one-line
description in ``field(metadata=...)`` so that validation, ``d3arc config show`` and the docs read
from one place. Values are SI (metres, seconds, hertz, bytes) except where the paper's convention is
clearer and the name says so (``_deg``, ``_dbm``, ``_db``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from d3arc.geo import WORLD_ORIGIN


def param(default: Any, description: str, *, unit: str = "", lo: float | None = None,
          hi: float | None = None, choices: tuple[str, ...] | None = None,
          length: int | None = None) -> Any:
    """A configuration field: default, one-line description, unit and the bounds validation enforces.

    ``lo``/``hi`` are inclusive bounds applied to a number or to every item of a list; ``length`` fixes
    a list's length; ``choices`` restricts a string.
    """
    meta = {"description": description, "unit": unit, "lo": lo, "hi": hi,
            "choices": choices, "length": length}
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=meta)
    return field(default=default, metadata=meta)


STRATEGIES = ("d3arc", "d3ar", "ch-rbs", "h-rbs", "random")


@dataclass(frozen=True)
class MissionConfig:
    name: str = param("default", "Mission name; namespaces the Zenoh keys d3arc/<name>/...")
    robots: int = param(2, "Number of UAV robots in the mission (the paper evaluates up to 4)", lo=1, hi=16)
    time_limit_s: float = param(180.0, "Mission time limit t_thr on the simulation clock", unit="s", lo=1.0)
    limited_detection_share: float = param(
        0.5, "Largest share of robots drawn per mission as limited-detection (confidence capped below eta_min)",
        lo=0.0, hi=1.0)
    limited_detection_cap: float = param(
        0.7, "Confidence cap applied to limited-detection robots; must stay below d3arc.eta_min", lo=0.0, hi=1.0)
    fire_site: int = param(-1, "Fire site index 0..13; -1 draws one from the seed", lo=-1, hi=13)
    fire_enabled: bool = param(True, "False gives a world with no fire (false-positive tests)")
    base_station_site: int = param(-1, "Base-station (and RC) site index 0..1; -1 draws one from the seed",
                                   lo=-1, hi=1)
    strategy: str = param("ch-rbs", "Decision strategy", choices=STRATEGIES)
    seed: int = param(1, "Seed of every random draw in the mission (world, resources, candidates)", lo=0)
    altitude_m: float = param(20.0, "Take-off altitude above the spawn point before the mission starts",
                              unit="m", lo=2.0, hi=160.0)


@dataclass(frozen=True)
class SensingConfig:
    lidar_count: int = param(6, "Number of LiDAR range sensors spread over 360 degrees", lo=1, hi=72)
    lidar_range_m: float = param(40.0, "Maximum LiDAR range", unit="m", lo=0.5)
    lidar_rate_hz: float = param(10.0, "LiDAR update rate on the simulation clock", unit="Hz", lo=0.1)
    lidar_elevations_deg: list[float] = param([0.0, -15.0], "The LiDAR's beam layers, degrees above the horizon "
                                              "(negative: below); each bin reads the nearest over them (its "
                                              "horizontal distance). The layer below sees a tree top ahead and "
                                              "below before the level one can", unit="deg", lo=-60.0, hi=60.0)
    rangefinder_down: bool = param(True, "A downward distance sensor beside the LiDARs (their range and rate; "
                                         "DISTANCE_SENSOR facing down): descending onto what is below is "
                                         "suppressed within sd_min, which the level LiDARs cannot see")
    safety_distance_m: float = param(2.0, "LiDAR safety distance sd_min: motion toward a closer obstacle is "
                                          "suppressed", unit="m", lo=0.0)
    camera_fps: float = param(11.0, "Camera frame rate I_camera on the simulation clock", unit="Hz", lo=0.1)
    camera_width_px: int = param(1920, "Nominal camera resolution, width", unit="px", lo=16)
    camera_height_px: int = param(1080, "Nominal camera resolution, height", unit="px", lo=16)
    camera_hfov_deg: float = param(90.0, "Camera horizontal field of view", unit="deg", lo=1.0, hi=170.0)
    frame_size_bytes: int = param(519_000, "Camera frame size w_camera charged by the transmission-time "
                                           "model (519 KB)", unit="B", lo=1)
    charge_encoded_size: bool = param(False, "Charge the encoded size of the frames that travel instead of "
                                             "frame_size_bytes")
    render_width_px: int = param(160, "Rendering width of the frames fed to the CNNs", unit="px", lo=16)
    render_height_px: int = param(90, "Rendering height of the frames fed to the CNNs", unit="px", lo=16)
    sensing_period_s: float = param(3.0, "Sensing period s of every robot", unit="s", lo=0.01)


@dataclass(frozen=True)
class ComputeConfig:
    cpu_freq_min_hz: float = param(1.5e9, "Lowest CPU frequency f_min drawn per robot per timestep", unit="Hz",
                                   lo=1e6)
    cpu_freq_max_hz: float = param(3.2e9, "Highest CPU frequency f_max drawn per robot per timestep", unit="Hz",
                                   lo=1e6)
    cpu_freq_fixed_hz: float = param(0.0, "Fix the CPU frequency instead of drawing it; 0 draws", unit="Hz",
                                     lo=0.0)
    cpu_cores: int = param(6, "CPU cores n_cpu used by onboard detection", lo=1, hi=512)
    cpu_esc: float = param(1e-28, "CPU effective switched capacitance varsigma", lo=0.0)
    flops_per_cycle: float = param(8.0, "FLOPs per cycle c per core", lo=1e-3)


@dataclass(frozen=True)
class NetworkConfig:
    tx_power_min_dbm: float = param(14.0, "Lowest transmit power p_min", unit="dBm", lo=-50.0, hi=60.0)
    tx_power_max_dbm: float = param(33.0, "Highest transmit power p_max", unit="dBm", lo=-50.0, hi=60.0)
    target_signal_dbm: float = param(-80.0, "Target received signal strength tp", unit="dBm", lo=-200.0, hi=60.0)
    carrier_hz: float = param(2.4e9, "Carrier frequency f of the RC antenna", unit="Hz", lo=1e6)
    reference_distance_m: float = param(1.0, "Reference distance d0 of the path-loss model", unit="m", lo=1e-3)
    bandwidth_min_hz: float = param(15e6, "Lowest bandwidth b_min drawn per robot per timestep", unit="Hz",
                                    lo=1.0)
    bandwidth_max_hz: float = param(30e6, "Highest bandwidth b_max drawn per robot per timestep", unit="Hz",
                                    lo=1.0)
    bandwidth_fixed_hz: float = param(0.0, "Fix the bandwidth instead of drawing it; 0 draws", unit="Hz", lo=0.0)
    se_min: float = param(0.12, "Lowest spectral efficiency se_min", unit="bit/s/Hz", lo=0.0)
    se_max: float = param(4.0, "Highest spectral efficiency se_max", unit="bit/s/Hz", lo=0.0)
    noise_density_dbm_hz: float = param(-158.0, "White Gaussian noise power spectral density N0",
                                        unit="dBm/Hz", lo=-250.0, hi=0.0)
    path_loss_exponent: float = param(3.8, "Path-loss exponent e", lo=1.0, hi=8.0)
    shadow_fading_db: float = param(8.0, "Standard deviation of the log-normal shadow fading, drawn per robot "
                                         "per timestep", unit="dB", lo=0.0)
    cfa_radius_m: float = param(100.0, "CFA distance radius delta_CFA: robots within it hear a CFA broadcast",
                                unit="m", lo=0.0)


@dataclass(frozen=True)
class PhysicalConfig:
    mass_kg: float = param(1.816, "Take-off mass of one robot (3DR Iris class)", unit="kg", lo=0.05)
    propellers: int = param(4, "Number of propellers", lo=3, hi=12)
    propeller_radius_m: float = param(0.1, "Propeller radius", unit="m", lo=0.01)
    speed_m_s: float = param(5.0, "Cruise speed v (horizontal speed limit)", unit="m/s", lo=0.1, hi=30.0)
    vertical_speed_m_s: float = param(2.0, "Vertical speed limit (not in the paper; PX4 MPC_Z_VEL_MAX_UP-like)",
                                      unit="m/s", lo=0.1, hi=10.0)


@dataclass(frozen=True)
class D3arcConfig:
    region_size_m: float = param(60.0, "Cubic region size crs of the coverage history", unit="m", lo=1.0)
    axis_range_m: float = param(20.0, "Axes movement range: each of dx, dy, dz is drawn in [-r, r]", unit="m",
                                lo=0.0)
    body_rotation_range_deg: float = param(90.0, "Body rotation range: yaw change drawn in [-r, r]", unit="deg",
                                           lo=0.0, hi=180.0)
    camera_tilt_min_deg: float = param(0.0, "Lowest gimbal tilt below the horizon", unit="deg", lo=0.0, hi=90.0)
    camera_tilt_max_deg: float = param(90.0, "Highest gimbal tilt below the horizon (90 = straight down)",
                                       unit="deg", lo=0.0, hi=90.0)
    time_tolerance_s: float = param(0.2, "Readiness time tolerance tl: robots ready within it join a timestep",
                                    unit="s", lo=0.0)
    candidates: int = param(1000, "Number N of candidate actions scored per decision", lo=1)
    cfa_lambda: list[float] = param([1.0, 1.0, 1.0], "CFA penalty weights lambda1..3 (distance, direction, "
                                                     "rotation)", lo=0.0, length=3)
    reward_mu: list[float] = param([1.0, 2.0, 1.0, 2.0], "Objective weights mu1..4 (confidence, constraints, "
                                                         "time, area prioritization)", lo=0.0, length=4)
    eta_min: float = param(0.75, "Minimum confidence threshold eta_min that completes the mission", lo=0.0, hi=1.0)
    eta_int: float = param(0.2, "Intermediate confidence threshold eta_int", lo=0.0, hi=1.0)
    eta_cfa: float = param(0.5, "CFA confidence threshold eta_cfa (not given by the paper; eta_int < it < "
                                "eta_min)", lo=0.0, hi=1.0)
    decrease_factors: list[float] = param([0.03, 0.10, 0.10], "Action-range decrease factors fv (axes, body "
                                                              "rotation, camera tilt) as fractions", lo=0.0,
                                          hi=1.0, length=3)
    cfa_factor: float = param(2.0, "CFA factor fv_CFA: speed multiplied and sensing divided by it", lo=1.0)
    cfa_max_travel_s: float = param(
        30.0, "Longest travel, at the CFA speed (cruise x fv_CFA), to a call's reported position for which a robot "
              "joins it: the paper's 'excessive travel time' (no number given; a sixth of the 3-minute limit)",
        unit="s", lo=0.0)
    early_stop_patience: int = param(2, "Early mission completion patience esp (consecutive timesteps)", lo=1)
    low_confidence_threshold: int = param(2, "Consecutive intermediate-confidence timesteps c_thr before the "
                                             "ranges expand", lo=1)
    rho: float = param(1.0, "Penalty per visit of an uninformative region (rho >= 1)", lo=1.0)


@dataclass(frozen=True)
class RfnnConfig:
    robot_inputs: int = param(11, "Robot RFNN input features: 8 state values + offload flag + one-hot of 2 "
                                  "onboard models", lo=1)
    robot_layers: list[int] = param([128, 64, 32], "Robot RFNN hidden layer widths", lo=1)
    rc_inputs: int = param(13, "RC RFNN input features: 8 state values + 5 action values", lo=1)
    rc_layers: list[int] = param([128, 64, 64, 32], "RC RFNN hidden layer widths", lo=1)
    warmup_samples: int = param(115_000, "Warm-up samples collected for training", lo=1)
    batch_size: int = param(128, "Training batch size", lo=1)
    optimizer: str = param("adam", "Training optimizer", choices=("adam",))
    learning_rate: float = param(3e-4, "Adam learning rate (the paper's 5e-6 does not converge within "
                                 "2000 epochs on this stack's data: docs/learning.md)", lo=0.0, hi=1.0)
    epochs: int = param(2000, "Maximum training epochs", lo=1)
    split: list[float] = param([0.85, 0.10, 0.05], "Train / validation / evaluation shares of the samples",
                               lo=0.0, hi=1.0, length=3)
    dropout: float = param(0.1, "Dropout probability", lo=0.0, hi=1.0)
    early_stopping_patience: int = param(10, "Early-stopping patience in epochs", lo=1)


@dataclass(frozen=True)
class CvConfig:
    conv_layers: int = param(11, "Convolutional layers of both CNNs", lo=1)
    fc_layers: int = param(2, "Fully connected layers of both CNNs", lo=1)
    activation: str = param("leaky_relu", "Activation function", choices=("leaky_relu",))
    learning_rate: float = param(2e-4, "CNN training learning rate", lo=0.0, hi=1.0)
    paper_params: float = param(36.5e6, "Trainable parameters of the paper's CNNs", lo=0.0)
    full_gflops: float = param(20.23, "Complexity alpha of the Full CNN used by the time model", unit="GFLOP",
                               lo=0.0)
    quantized_gflops: float = param(5.05, "Complexity alpha of the Quantized CNN used by the time model",
                                    unit="GFLOP", lo=0.0)
    full_precision: str = param("float32", "Precision of the Full CNN", choices=("float32",))
    quantized_precision: str = param("qint8", "Precision of the Quantized CNN", choices=("qint8",))


@dataclass(frozen=True)
class HeuristicConfig:
    transmission_threshold: float = param(0.85, "H-RBS thr1: offload when rate / (b_max * se_max) clears it",
                                          lo=0.0, hi=1.0)
    processing_threshold: float = param(0.65, "H-RBS thr2: compute onboard when f / f_max clears it", lo=0.0,
                                        hi=1.0)


@dataclass(frozen=True)
class WorldConfig:
    size_x_m: float = param(530.0, "World width (east)", unit="m", lo=10.0)
    size_y_m: float = param(530.0, "World depth (north)", unit="m", lo=10.0)
    size_z_m: float = param(165.0, "World height, terrain and flight ceiling included", unit="m", lo=10.0)
    fire_height_m: float = param(46.0, "Height of the fire with its smoke", unit="m", lo=0.1)
    fire_sites: int = param(14, "Number of candidate fire sites", lo=1, hi=64)
    base_station_sites: int = param(2, "Number of candidate base-station sites", lo=1, hi=8)
    seed: int = param(7, "Seed of the terrain and forest (the world itself, shared by every mission)", lo=0)
    # Where the world lies on Earth: flight-sim reports positions about it and each agent places its
    # vehicle's home with it, so both must read the same one (default: PX4 SITL's default home).
    origin_lat_deg: float = param(WORLD_ORIGIN[0], "Latitude of the world origin (its south-west corner, at "
                                  "the floor), WGS84", unit="deg", lo=-89.0, hi=89.0)
    origin_lon_deg: float = param(WORLD_ORIGIN[1], "Longitude of the world origin, WGS84", unit="deg",
                                  lo=-180.0, hi=180.0)
    origin_alt_m: float = param(WORLD_ORIGIN[2], "Altitude of the world origin (the world's floor) above mean "
                                "sea level", unit="m", lo=-500.0, hi=9000.0)


@dataclass(frozen=True)
class CampaignConfig:
    cpus_per_mission: float = param(
        2.0, "CPUs one mission of a campaign asks of a Dask worker's CPU resource (its processes' share)",
        lo=0.01)
    mission_wall_limit_s: float = param(
        900.0, "Wall seconds after which a campaign's mission is given up and recorded as failed",
        unit="s", lo=1.0)


@dataclass(frozen=True)
class SecurityConfig:
    # Empty by default: no signing, so every mission's bytes stay what they were (d3arc/config/keys.py).
    mavlink_key_file: str = param(
        "", "File of MAVLink 2 signing keys (64 hex digits: one key, or one 'SYSID KEY' line per vehicle); "
            "empty: MAVLink unsigned. Relative to the working directory")


@dataclass(frozen=True)
class Config:
    mission: MissionConfig = field(default_factory=MissionConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    compute: ComputeConfig = field(default_factory=ComputeConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    physical: PhysicalConfig = field(default_factory=PhysicalConfig)
    d3arc: D3arcConfig = field(default_factory=D3arcConfig)
    rfnn: RfnnConfig = field(default_factory=RfnnConfig)
    cv: CvConfig = field(default_factory=CvConfig)
    heuristic: HeuristicConfig = field(default_factory=HeuristicConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    campaign: CampaignConfig = field(default_factory=CampaignConfig)
    security: SecurityConfig = field(default_factory=SecurityConfig)


# Pairs (section, low field, high field) that must satisfy low <= high, and strict orderings.
ORDERED_PAIRS: tuple[tuple[str, str, str], ...] = (
    ("compute", "cpu_freq_min_hz", "cpu_freq_max_hz"),
    ("network", "tx_power_min_dbm", "tx_power_max_dbm"),
    ("network", "bandwidth_min_hz", "bandwidth_max_hz"),
    ("network", "se_min", "se_max"),
    ("d3arc", "camera_tilt_min_deg", "camera_tilt_max_deg"),
)
