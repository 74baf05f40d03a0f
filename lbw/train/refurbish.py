"""The paper's refurbishment of a watched car's waypoint labels (its step 2): the observed labels
blended with an ego-only model's prediction from the watched car's estimated view,
``beta * observed + (1 - beta) * predicted``. Training (``lbw.train.bc.refurbished_labels``) and
the drive recordings (``lbw.record.dataset``) both use this one formula."""

from __future__ import annotations

import numpy as np


def refurbish(observed: np.ndarray, predicted: np.ndarray, beta: float) -> np.ndarray:
    """``(n, K, 2)`` float32 refurbished waypoints [m] from the observed and predicted ones."""
    return (beta * np.asarray(observed) + (1.0 - beta) * np.asarray(predicted)).astype(np.float32)
