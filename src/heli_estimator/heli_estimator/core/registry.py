"""Imports every estimator module so that its ``@register`` decorators run. Add new estimators here."""
from heli_estimator.core import truth  # noqa: F401
