"""Does a retrained checkpoint reproduce a reference one (docs/decisions.md#training-reproducibility)?

Training is seeded and single-threaded, so on one machine a retraining is bitwise equal to the first. Across
machines it is not: another CPU rounds torch's vectorised kernels and the BLAS differently, the weights
differ in their last bits and early stopping may keep another step. So:

* where the two checkpoints' machine fingerprints match (:mod:`heli_estimator.core.fingerprint`), every
  tensor and all metadata but time stamps and durations must be equal (:func:`compare_checkpoints`);
* elsewhere (fingerprints differ, or one is unknown), within a stated tolerance: the test MSE on DTE within
  :data:`TEST_MSE_RTOL` of the reference's, and β̂ of the two networks on the reference's DTE rows apart by
  an RMS of at most :data:`PREDICTION_RTOL` × the reference's test RMSE (they disagree with each other far
  less than either does with the truth).

    python -m heli_estimator.training_reproduction NEW_DIR [REFERENCE_DIR] [--data-dir DIR]

compares every checkpoint of NEW_DIR with the one of the same name in REFERENCE_DIR (default: the installed
checkpoints, :func:`heli_estimator.core.paths.default_model_dir`), one line each, and exits 0 when every one
reproduces (``make train-check``).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heli_estimator.core.checkpoint import CHECKPOINT_SUFFIX, compare_checkpoints, load_checkpoint, machine_differences
from heli_estimator.core.dataset import TEST
from heli_estimator.core.narx import axis_dataset
from heli_estimator.core.paths import default_model_dir
from heli_estimator.training_data import OPENLOOP, load_datasets
from heli_estimator.training_metrics import mse, predict

__all__ = ["PREDICTION_RTOL", "TEST_MSE_RTOL", "Reproduction", "check_reproduction", "main"]

TEST_MSE_RTOL = 0.10  # |test MSE − reference's| ≤ 10 % of the reference's
PREDICTION_RTOL = 0.20  # RMS(β̂ − β̂_reference) on DTE ≤ 20 % of the reference's test RMSE


@dataclass(frozen=True)
class Reproduction:
    """A retrained checkpoint against its reference."""

    name: str
    machine_differences: list[str]  # [] → same fingerprint: bitwise equality expected
    bitwise_differences: list[str]  # compare_checkpoints (tensors, metadata)
    test_mse_nm2: float  # the retrained network on DTE
    reference_test_mse_nm2: float
    prediction_rms_nm: float  # RMS of β̂ − β̂_reference on the reference's DTE rows

    @property
    def bitwise_expected(self) -> bool:
        return not self.machine_differences

    @property
    def test_mse_relative_difference(self) -> float:
        return abs(self.test_mse_nm2 - self.reference_test_mse_nm2) / self.reference_test_mse_nm2

    @property
    def prediction_relative_rms(self) -> float:
        return self.prediction_rms_nm / math.sqrt(self.reference_test_mse_nm2)

    @property
    def within_tolerance(self) -> bool:
        return self.test_mse_relative_difference <= TEST_MSE_RTOL and self.prediction_relative_rms <= PREDICTION_RTOL

    @property
    def reproduced(self) -> bool:
        """Bitwise where the fingerprints match, within the tolerance elsewhere."""
        return not self.bitwise_differences if self.bitwise_expected else self.within_tolerance

    def describe(self) -> str:
        numbers = (
            f"test MSE {self.test_mse_nm2:.7e} vs {self.reference_test_mse_nm2:.7e} N²m² "
            f"({self.test_mse_relative_difference:.2e} relative, tolerance {TEST_MSE_RTOL:g}), β̂ on DTE apart by "
            f"{self.prediction_relative_rms:.2e} of the test RMSE (tolerance {PREDICTION_RTOL:g})"
        )
        if self.bitwise_expected:
            how = "same machine fingerprint: bitwise " + (
                "equal" if not self.bitwise_differences else f"NOT equal ({len(self.bitwise_differences)} differences)"
            )
        else:
            how = f"other machine ({'; '.join(self.machine_differences)}): within tolerance " + (
                "yes" if self.within_tolerance else "NO"
            )
        return f"{self.name}: {how}; {numbers}"


def check_reproduction(
    new: str | Path, reference: str | Path, *, data_dir: str | None = None, test_source: Sequence[str] = (OPENLOOP,)
) -> Reproduction:
    """Checkpoint ``new`` against ``reference``: the fingerprints, the bitwise comparison and the tolerance
    figures on the reference's test set (its sensor preset and Ts; ``data_dir`` default: the package data)."""
    ref = load_checkpoint(reference)
    retrained = load_checkpoint(new, expect_axis=ref.axis, expect_kind=ref.kind)
    test_sets = load_datasets(
        list(test_source),
        TEST,
        ts_s=ref.ts_s,
        data_dir=data_dir,
        sensor_preset=ref.sensor_preset,
    )
    x, y = axis_dataset(test_sets, ref.axis, ref.order)
    beta_ref = predict(ref.net, x)
    beta_new = predict(retrained.net, x)
    return Reproduction(
        name=Path(new).name,
        machine_differences=machine_differences(new, reference),
        bitwise_differences=compare_checkpoints(new, reference),
        test_mse_nm2=mse(beta_new, y),
        reference_test_mse_nm2=mse(beta_ref, y),
        prediction_rms_nm=float(np.sqrt(mse(beta_new, beta_ref))),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docstring): 0 when every checkpoint of NEW_DIR reproduces its reference."""
    ap = argparse.ArgumentParser(
        prog="python -m heli_estimator.training_reproduction", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("new_dir", help="retrained checkpoints (e.g. make train-check's runs/train-check)")
    ap.add_argument(
        "reference_dir", nargs="?", default=None, help="reference checkpoints (default: the installed ones)"
    )
    ap.add_argument("--data-dir", default=None, help="directory of the open-loop DTE sets (default: package data/)")
    args = ap.parse_args(argv)
    reference_dir = Path(args.reference_dir) if args.reference_dir else default_model_dir()
    names = sorted(
        p.name for p in Path(args.new_dir).glob(f"*{CHECKPOINT_SUFFIX}") if (reference_dir / p.name).is_file()
    )
    if not names:
        print(f"no checkpoint of {args.new_dir} has a namesake in {reference_dir}", file=sys.stderr)
        return 3
    results = [check_reproduction(Path(args.new_dir) / n, reference_dir / n, data_dir=args.data_dir) for n in names]
    for r in results:
        print(r.describe())
    failed = [r.name for r in results if not r.reproduced]
    print(
        f"{len(results)} checkpoint(s) against {reference_dir}: "
        + ("every one reproduces" if not failed else f"{len(failed)} do not: {', '.join(failed)}")
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
