"""The forward-looking policies give their network's estimate of what they chose, from the one batched
pass that chose it; the heuristic and random policies give None."""

import numpy as np
import pytest

from d3arc.config import load
from d3arc.decision import (ROBOT_ACTIONS, ActionRanges, Bounds, RcContext, RcState, RobotState, choose_detection,
                            rc_policy, robot_policy, sample_candidates)
from d3arc.decision import rfnn
from d3arc.decision.policies import ForwardLookingRc, ForwardLookingRobot, decide_motion, detection_choice

CFG = load()
STATE = RcState(100, 100, 40, 0, 45, 80, 0.1, 3)


def candidates(n):
    return sample_candidates(np.random.default_rng(2), n, STATE.position, 0.0, 45.0, ActionRanges.from_config(CFG),
                             Bounds.world(CFG))


class FakeEstimator:
    """Fixed scores per candidate, and how often it was asked."""

    def __init__(self, scores):
        self.scores, self.calls = np.asarray(scores, dtype=np.float64), 0

    def __call__(self, features):
        self.calls += 1
        assert len(features) == len(self.scores)
        return self.scores


def test_the_rc_estimate_is_the_networks_output_for_the_pick_before_the_ap_term():
    fake = FakeEstimator([0.1, 0.5, 0.4])
    policy = ForwardLookingRc(fake, mu4=1.0)
    ap = np.array([0.0, 1.0, 0.0])                    # scores 0.1, -0.5, 0.4: the third wins
    choice = decide_motion(policy, STATE, candidates(3), RcContext(np.random.default_rng(0), ap))
    assert (choice.index, choice.estimate) == (2, 0.4)
    assert choice.estimate_of(1) == 0.5 and fake.calls == 1
    # Without AP (D3AR) the network alone decides; choose() is the same pick.
    assert decide_motion(policy, STATE, candidates(3), RcContext(np.random.default_rng(0))).estimate == 0.5
    assert policy.choose(STATE, candidates(3), RcContext(np.random.default_rng(0), ap)) == 2


def test_a_single_candidate_gets_its_estimate_too():
    choice = decide_motion(ForwardLookingRc(FakeEstimator([-2.25])), STATE, candidates(1),
                           RcContext(np.random.default_rng(0)))
    assert (choice.index, choice.estimate) == (0, -2.25)


def small_robot_network():
    """A linear robot RFNN (unit input scaling): offload 0.4, Full 0.8, Quantized 0.3 whatever the state."""
    torch = pytest.importorskip("torch")
    model = rfnn.build(11, [], 0.0)
    with torch.no_grad():
        model.net[0].weight.zero_()
        model.net[0].weight[0, 8:] = torch.tensor([0.3, 0.7, 0.2])
        model.net[0].bias.fill_(0.1)
    model.eval()
    return model


def test_the_robot_estimate_is_its_networks_output_for_the_chosen_action():
    policy = ForwardLookingRobot(rfnn.Estimator(small_robot_network()))
    state = RobotState(0, 0, 0.5, 50, 20e6, 50e6, 0, 0)
    choice = detection_choice(policy, state, np.random.default_rng(0))
    assert ROBOT_ACTIONS[choice.index].label == "full"
    assert choice.estimate == pytest.approx(0.8, abs=1e-6)
    assert [choice.estimate_of(i) for i in range(3)] == pytest.approx([0.4, 0.8, 0.3], abs=1e-6)
    assert choose_detection(policy, state, np.random.default_rng(0)).label == "full"


def test_one_batched_pass_scores_all_three_actions():
    fake = FakeEstimator([0.2, 0.1, 0.9])
    choice = detection_choice(ForwardLookingRobot(fake), RobotState(0, 0, 0.5, 50, 20e6, 50e6, 0, 0),
                              np.random.default_rng(0))
    assert (choice.index, choice.estimate, fake.calls) == (2, 0.9, 1)


@pytest.mark.parametrize("strategy", ["ch-rbs", "h-rbs", "random"])
def test_policies_without_a_network_give_no_estimate(strategy):
    ap = np.linspace(0.0, 1.0, 20)
    motion = decide_motion(rc_policy(strategy, CFG), STATE, candidates(20), RcContext(np.random.default_rng(0), ap))
    assert 0 <= motion.index < 20 and motion.estimate is None and motion.estimates is None
    detection = detection_choice(robot_policy(strategy, CFG), RobotState(0, 0, 0.5, 50, 20e6, 50e6, 0, 0),
                                 np.random.default_rng(0))
    assert 0 <= detection.index < 3 and detection.estimate is None and detection.estimate_of(0) is None


def test_a_policy_with_only_choose_is_still_a_policy():
    class Nearest:
        name = "nearest"

        def choose(self, state, cands, ctx):
            return int(np.argmin(np.linalg.norm(cands.actions[:, :3], axis=1)))

    c = candidates(20)
    choice = decide_motion(Nearest(), STATE, c, RcContext(np.random.default_rng(0)))
    assert choice.index == Nearest().choose(STATE, c, None) and choice.estimate is None
