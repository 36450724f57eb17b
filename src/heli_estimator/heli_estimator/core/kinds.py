"""The learned model kinds, one definition: the networks of :mod:`heli_estimator.core.model` and the
estimators of the same names (:mod:`heli_estimator.core.learned`). Torch-free, so that the estimator
catalogue and the batched engine can name them without importing torch."""

from __future__ import annotations

KIND_CNN = "cnn"  # Fig. 3 / eqs. (11)-(15)
KIND_MLP = "mlp"  # Table 2 baseline: one hidden layer
KIND_DNN = "dnn"  # Table 2 baseline: five hidden layers
KINDS = (KIND_CNN, KIND_MLP, KIND_DNN)
