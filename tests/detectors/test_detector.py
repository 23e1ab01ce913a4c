"""The detector API, the SCS, the D-Fire loader and training's reproducibility, on models built here."""

from pathlib import Path

import numpy as np
import pytest
import torch

import detectors
from detectors import dfire
from detectors.model import FireNet, ModelSpec, count_flops, count_params
from detectors.train import TrainOptions, train

TINY = ModelSpec(input_height=36, input_width=64, widths=(4,) * 11, strides=(2, 1, 2, 1, 2, 1, 1, 1, 1, 1, 1),
                 hidden=8)


@pytest.fixture(scope="module")
def tiny_weights(tiny_dfire, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("weights")
    train(TrainOptions(data=tiny_dfire, weights_dir=out, work_dir=out / "work", epochs=1, batch_size=8,
                       seed=3, progress=False, calibration_frames=16, spec=TINY), log=lambda _: None)
    return out


@pytest.mark.parametrize("kind", detectors.KINDS)
def test_predict_takes_odd_sizes_grey_frames_and_a_window(tiny_weights, kind):
    det = detectors.load(kind, tiny_weights)
    rng = np.random.default_rng(0)
    odd = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for h, w in [(1, 1), (7, 331), (1080, 1920), (36, 64)]]
    grey = rng.integers(0, 256, (50, 70), dtype=np.uint8)
    frames = odd + [grey, grey[:, :, None], np.repeat(grey[:, :, None], 3, axis=2)]
    p = det.predict(frames)
    assert p.shape == (len(frames),) and np.all((p >= 0) & (p <= 1))
    # A one-channel frame is the same picture as its three-equal-channel BGR twin.
    assert p[-3] == pytest.approx(p[-1]) and p[-2] == pytest.approx(p[-1])
    window = np.stack([rng.integers(0, 256, (90, 160, 3), dtype=np.uint8)] * 33)
    assert det.predict(window).shape == (33,)
    assert det.predict(list(window)) == pytest.approx(det.predict(window))


@pytest.mark.parametrize("bad, words", [
    ([], "empty batch"),
    (np.zeros((0, 90, 160, 3), np.uint8), "empty batch"),
    (np.zeros((90, 160, 3), np.uint8), "pass [frame]"),
    ([np.zeros((90, 160, 4), np.uint8)], "HxWx3"),
    ([np.zeros((90, 160, 3), np.float32)], "uint8"),
    ([np.zeros((0, 160, 3), np.uint8)], "empty frame"),
    ([np.zeros(10, np.uint8)], "HxWx3"),
])
def test_predict_refuses_bad_batches_clearly(tiny_weights, bad, words):
    det = detectors.load("quantized", tiny_weights)
    with pytest.raises(ValueError, match=words.replace("[", r"\[").replace("]", r"\]")):
        det.predict(bad)


def test_load_names_what_is_missing(tmp_path):
    with pytest.raises(ValueError, match="unknown detector kind"):
        detectors.load("huge")
    with pytest.raises(FileNotFoundError, match="d3arc detector train"):
        detectors.load("full", tmp_path)


def test_stable_confidence_score():
    scs = detectors.stable_confidence_score
    assert scs([0.9] * 33) == pytest.approx(0.9)
    assert scs([0.8, 0.6]) == pytest.approx(0.7 - 0.1)
    assert scs([0.0, 1.0]) == 0.0  # mean 0.5, std 0.5
    assert scs([0.0, 0.0, 0.0, 1.0]) == 0.0  # mean 0.25 - std 0.43 < 0: floored, never negative
    assert scs(np.array([0.5])) == 0.5 and scs([]) == 0.0
    with pytest.raises(ValueError):
        scs([0.5, float("nan")])


def test_dfire_loader_reads_the_layout(tiny_dfire, tmp_path):
    train_samples = dfire.list_samples(tiny_dfire, "train")
    assert len(train_samples) == 24 and [s.image.name for s in train_samples] == sorted(
        s.image.name for s in train_samples)
    # Sample 0 has no label file, sample 1 only a smoke box: negative and positive as D-Fire means them.
    assert not train_samples[0].positive and train_samples[1].positive
    assert [b.cls for b in train_samples[1].boxes] == [dfire.SMOKE]
    assert {b.cls for b in train_samples[3].boxes} == {dfire.SMOKE, dfire.FIRE}
    x, y = dfire.load_images(train_samples, 64, 36)
    assert x.shape == (24, 36, 64, 3) and x.dtype == np.uint8 and y.tolist() == [i % 2 for i in range(24)]
    with pytest.raises(FileNotFoundError, match="splits here: test, train"):
        dfire.list_samples(tiny_dfire, "val")
    bad = tmp_path / "labels"
    bad.mkdir()
    (bad / "x.txt").write_text("7 0.5 0.5 0.1 0.1\n")
    with pytest.raises(ValueError, match="neither smoke"):
        dfire.parse_label(bad / "x.txt")


def test_model_has_the_papers_layer_count_and_measured_size():
    net = FireNet(ModelSpec())
    convs = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    fcs = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert len(convs) == 11 and len(fcs) == 2
    assert all(isinstance(b.act, torch.nn.LeakyReLU) for b in net.features)
    assert count_params(net) > 0 and count_flops(net, ModelSpec()) > 2 * sum(c.weight.numel() for c in convs)


def test_training_resumes_to_the_same_weights(tiny_dfire, tmp_path):
    def run(work, **kw):
        opts = TrainOptions(data=tiny_dfire, weights_dir=work / "w", work_dir=work, epochs=2, batch_size=8,
                            seed=5, progress=False, calibration_frames=8, spec=TINY, **kw)
        train(opts, log=lambda _: None)
        return torch.load(work / "w" / "full.pt", weights_only=True)["state_dict"]

    straight = run(tmp_path / "a")
    with pytest.raises(FileNotFoundError):
        run(tmp_path / "b", stop_after=1)  # an interrupted run leaves a checkpoint and no weights
    resumed = run(tmp_path / "b", resume=True)
    for k in straight:
        assert torch.equal(straight[k], resumed[k]), k


def test_roc_and_auc_count_ties_as_half():
    from detectors.evaluate import auc, quality, roc_curve

    labels = np.array([1, 1, 0, 0])
    assert auc(np.array([0.9, 0.8, 0.2, 0.1]), labels) == 1.0
    assert auc(np.array([0.1, 0.2, 0.8, 0.9]), labels) == 0.0
    assert auc(np.full(4, 0.5), labels) == 0.5  # one tied run: the diagonal
    assert auc(np.array([0.9, 0.5, 0.5, 0.1]), labels) == pytest.approx(0.875)
    fpr, tpr = roc_curve(np.array([0.9, 0.5, 0.5, 0.1]), labels)
    assert (fpr[0], tpr[0], fpr[-1], tpr[-1]) == (0, 0, 1, 1) and np.all(np.diff(fpr) >= 0)
    q = quality(np.array([0.9, 0.4, 0.6, 0.1]), labels)
    assert (q["tp"], q["fn"], q["fp"], q["tn"]) == (1, 1, 1, 1) and q["accuracy"] == 0.5
    assert np.isnan(auc(np.array([0.3, 0.7]), np.array([1, 1])))


def test_a_set_without_split_folders_trains_and_evaluates(tmp_path):
    from .conftest import write_tiny_dfire
    from detectors.evaluate import evaluate

    root = write_tiny_dfire(tmp_path / "flat", {None: 16})
    train(TrainOptions(data=root, weights_dir=tmp_path / "w", work_dir=tmp_path / "work", epochs=1, batch_size=8,
                       progress=False, calibration_frames=8, spec=TINY), log=lambda _: None)
    r = evaluate(root, "test", tmp_path / "w", repeats=1)
    assert r["full"]["frames"] == r["quantized"]["frames"] == 16
