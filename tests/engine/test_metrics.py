"""The region errors of deepao eval / bench accuracy: halo (near depth edges) and crease."""

import math

import numpy as np

from deepao.engine.metrics import HALO_PX, edge_band, image_metrics, mean_metrics


def _step(h=32, w=40, x0=20):
    d = np.full((h, w), 2.0, np.float32)
    d[:, x0:] = 5.0            # a silhouette: near plane left, far plane right
    return d


def test_edge_band_is_3px_either_side_of_a_depth_step():
    band = edge_band(_step())
    cols = np.flatnonzero(band.any(axis=0))
    assert cols.min() == 20 - 1 - HALO_PX and cols.max() == 20 + HALO_PX
    assert band[:, cols].all()                      # full height, nothing else
    assert not edge_band(np.full((16, 16), 3.0)).any()
    smooth = np.tile(np.linspace(1.0, 1.3, 64), (8, 1))   # a slanted plane: 0.5 % steps
    assert not edge_band(smooth).any()


def test_background_next_to_geometry_is_an_edge_and_background_is_not_scored():
    d = np.full((20, 20), 1.0)
    d[:, :10] = 0.0
    band = edge_band(d)
    assert not band[:, :10].any()
    assert band[:, 10:10 + HALO_PX + 1].all() and not band[:, 10 + HALO_PX + 1:].any()


def test_region_errors_measure_only_their_pixels():
    d = _step()
    gt = np.ones_like(d)
    gt[:, :5] = 0.5                                  # a crease far from the edge
    pred = gt.copy()
    pred[:, 18:22] += 0.2                            # a halo at the edge
    m = image_metrics(pred, gt, d)
    band = edge_band(d)
    want_halo = math.sqrt(float(np.mean(((pred.astype(float) - gt)[band]) ** 2)))
    assert abs(m["halo_rmse"] - want_halo) < 1e-9 and m["halo_rmse"] > 0.1
    assert m["crease_rmse"] == 0.0
    pred2 = gt.copy()
    pred2[:, :5] = 0.9                               # the crease missed
    m2 = image_metrics(pred2, gt, d)
    assert abs(m2["crease_rmse"] - 0.4) < 1e-6 and m2["halo_rmse"] == 0.0
    assert "halo_rmse" not in image_metrics(pred, gt)    # without depth: the old four keys


def test_mean_skips_views_without_such_pixels():
    flat = np.full((16, 16), 2.0)
    a = image_metrics(np.ones((16, 16)), np.ones((16, 16)), flat)
    assert math.isnan(a["halo_rmse"]) and math.isnan(a["crease_rmse"])
    b = image_metrics(np.full((32, 40), 0.8), np.full((32, 40), 0.6), _step())
    m = mean_metrics([a, b])
    assert abs(m["halo_rmse"] - 0.2) < 1e-9 and abs(m["crease_rmse"] - 0.2) < 1e-9
    assert abs(m["rmse"] - 0.1) < 1e-9
