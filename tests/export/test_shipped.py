"""The shipped ``.deepao`` files are the exports of the trained models beside them: deepao's
presets (``model_export/models/``) each freeze ``training/models/<folder>/model.pt``, so a model
retrained without a re-export (or the other way round) fails here, not in a user's frame."""

import numpy as np
import pytest
import torch

from deepao.engine import format as fmt
from deepao.engine.inference.model_file import SHIPPED, SHIPPED_DIR
from deepao.model_export.freeze import freeze
from deepao.training.infer import shipped_model_path
from deepao.training.model import load_model


@pytest.mark.parametrize("preset", sorted(SHIPPED))
def test_each_shipped_model_is_the_export_of_its_trained_model(preset):
    shipped = fmt.load(SHIPPED_DIR / SHIPPED[preset])
    fresh = freeze(load_model(shipped_model_path(preset)))
    assert shipped.graph.to_dict() == fresh.graph.to_dict()
    assert np.array_equal(shipped.weights, fresh.weights)
    assert shipped.meta["config"] == fresh.meta["config"]
    # and the metrics it records are its checkpoint's
    assert shipped.meta["val"] == torch.load(shipped_model_path(preset), weights_only=True)["extra"]["val"]
