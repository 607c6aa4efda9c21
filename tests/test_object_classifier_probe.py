"""benchmarks/object_classifier_probe.py: an object's points are scale- and shift-free, the pool respects the mask."""

import math
import sys
from pathlib import Path

import torch
from torch_geometric.data import Data

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import object_classifier_probe as ocp  # noqa: E402


def _cloud(n=50, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, 2, generator=g) * torch.tensor([10.0, 4.0]), torch.rand(n, generator=g)


def test_normalise_points_centres_and_scales_to_unit_rms_radius():
    pix, t = _cloud()
    pts = ocp.normalise_points(pix + 100.0, t * 1e4)
    assert pts.shape == (50, 3)
    assert torch.allclose(pts[:, :2].mean(0), torch.zeros(2), atol=1e-5)
    assert math.isclose(float(pts[:, :2].pow(2).sum(1).mean()), 1.0, rel_tol=1e-5)
    assert math.isclose(float(pts[:, 2].min()), -0.5, abs_tol=1e-6) and math.isclose(float(pts[:, 2].max()), 0.5,
                                                                                        abs_tol=1e-6)


def test_normalise_points_is_invariant_to_the_objects_distance_and_place():
    pix, t = _cloud()
    near = ocp.normalise_points(pix * 2.5 + torch.tensor([30.0, -7.0]), t)
    far = ocp.normalise_points(pix, t)
    assert torch.allclose(near, far, atol=1e-5)
    # what the normalisation removes, size_features keeps: the log RMS radius grows by log 2.5
    grow = ocp.size_features(pix * 2.5)[0] - ocp.size_features(pix)[0]
    assert math.isclose(float(grow), math.log(2.5), rel_tol=1e-4)


def test_normalise_points_maps_polarity_to_plus_minus_one():
    pix, t = _cloud(4)
    pts = ocp.normalise_points(pix, t, torch.tensor([0, 1, 1, 0], dtype=torch.int8))
    assert pts[:, 3].tolist() == [-1.0, 1.0, 1.0, -1.0]


def test_window_objects_takes_each_instance_with_its_majority_class_and_skips_background():
    # instance 1: 3 events of class 2 and 1 of class 5 -> class 2; instance 2: class 7; instance 0 and class 0 ignored
    y = torch.tensor([2, 2, 2, 5, 7, 7, 7, 0, 3, 0])
    inst = torch.tensor([1, 1, 1, 1, 2, 2, 2, 2, 0, 0])
    g = Data(y=y, instance=inst, pix=torch.arange(20, dtype=torch.float32).reshape(10, 2),
             pos=torch.rand(10, 3), p=torch.zeros(10, dtype=torch.int8))
    objs = ocp.window_objects(g, polarity=False, min_events=1)
    assert [(o[0].shape[0], o[2]) for o in objs] == [(4, 2), (3, 7)]
    assert ocp.window_objects(g, polarity=False, min_events=4)[0][2] == 2 and len(
        ocp.window_objects(g, polarity=False, min_events=4)) == 1


def test_pointnet_ignores_padded_points():
    torch.manual_seed(0)
    net = ocp.PointNet(3, 5).eval()
    pts = torch.randn(1, 7, 3)
    mask = torch.ones(1, 7, dtype=torch.bool)
    padded = torch.cat([pts, torch.full((1, 5, 3), 50.0)], 1)
    pmask = torch.cat([mask, torch.zeros(1, 5, dtype=torch.bool)], 1)
    assert torch.allclose(net(pts, mask), net(padded, pmask), atol=1e-5)


def test_augment_rotates_and_mirrors_without_changing_radius_or_time():
    torch.manual_seed(0)
    pts = torch.randn(3, 20, 4)
    out = ocp.augment(pts)
    assert not torch.allclose(out[..., :2], pts[..., :2])
    assert torch.allclose(out[..., :2].norm(dim=-1), pts[..., :2].norm(dim=-1), atol=1e-5)
    assert torch.equal(out[..., 2:], pts[..., 2:])
