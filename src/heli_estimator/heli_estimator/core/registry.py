"""Imports every estimator module so that its ``@register`` decorators run. Add new estimators here."""
from heli_estimator.core import truth  # noqa: F401
from heli_estimator.core import reconstructor  # noqa: F401
from heli_estimator.core import learned  # noqa: F401  (cnn, mlp, dnn; torch imported lazily by the factory)
