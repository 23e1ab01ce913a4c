"""The shared decision core of D3ARC: states, actions, time model, rewards, mechanisms and strategies.

Pure functions and small classes, no I/O except loading and saving trained networks and normalisers.
Both the RC station and the UAV agents import it; see README.md here for the contract.
"""

from .actions import ActionRanges, Bounds, CandidateSet, heading_deg, hover_candidate, sample_candidates
from .cfa import (CfaCall, cfa_penalties, cfa_terms, choose_cfa_candidate, reached, should_call_for_aid,
                  should_join)
from .coverage import Category, RegionHistory
from .early_completion import EarlyCompletion, EarlyStep
from .policies import (MECHANISMS, Mechanisms, RcContext, RcPolicy, RobotContext, RobotPolicy, choose_detection,
                       mechanisms, needs_networks, rc_policy, robot_policy)
from .reward import (Normaliser, RewardTerms, bound_violation, constraint_penalty, cooperative_confidence,
                     mutual_reward)
from .rfnn import MissingNetworkError
from .rng import Resources, draw_resources, limited_detection_robots, link_rate_bps, stream
from .robot import CfaTracker, cfa_move, detection_times, robot_state
from .state import (ONBOARD_MODELS, ROBOT_ACTIONS, RcState, RobotAction, RobotState, rc_features,
                    robot_action_matrix, robot_features)
from .timing import (command_movement_time_s, computation_time_s, frames_per_window, movement_time_s,
                     transmission_time_s, window_computation_time_s, window_frames, window_transmission_time_s)
