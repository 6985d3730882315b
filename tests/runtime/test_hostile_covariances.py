"""Covariances in a model file are checked at load (issue 17): the sampler takes their square
roots after clipping negative eigenvalues, so a matrix that is not a covariance would be
sampled silently as some other one. Each test mutates the bundled phase model
(``samples/cmu07_walk.npz``): its ``start/cov``, and a first-frame distribution written into
it (a phase model does not sample ``first/*``, but the loader checks them all the same)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.runtime.hostile_files import SAMPLE, array, edited, refused
from varimo.runtime.model import load
from varimo.runtime.model_file import COV_TOL


def _start_cov() -> np.ndarray:
    return array("start/cov").copy()


def test_the_bundled_covariance_passes():
    c = _start_cov()
    w = np.linalg.eigvalsh(c)
    assert w.min() > -COV_TOL * w.max()  # singular to rounding is a covariance
    assert load(SAMPLE).phase.start_cov.shape == c.shape


def test_an_indefinite_start_covariance_is_refused(tmp_path):
    c = _start_cov()
    w, v = np.linalg.eigh(c)
    w[0] = -0.01 * w[-1]  # one direction with a negative variance, 1 % of the largest
    bad = (v * w) @ v.T
    bad = (bad + bad.T) / 2
    err = refused(edited(tmp_path / "neg.npz", start__cov=bad),
                  r"array 'start/cov' has eigenvalue -0\.000\d+ .*positive semi-definite")
    assert "neg.npz" in str(err)


def test_an_asymmetric_start_covariance_is_refused(tmp_path):
    c = _start_cov()
    c[0, 1] += 1e-3 * np.abs(c).max()
    refused(edited(tmp_path / "asym.npz", start__cov=c),
            r"array 'start/cov' is not symmetric .*expected a covariance")


def test_a_non_finite_start_covariance_is_refused(tmp_path):
    c = _start_cov()
    c[2, 2] = np.nan
    refused(edited(tmp_path / "nan.npz", start__cov=c), r"'start/cov' has NaN or infinite")


@pytest.mark.parametrize("cov, match", [
    ([[1.0, 0.0], [0.0, -1.0]], r"array 'first/cov' has eigenvalue -1 \(largest 1\)"),
    ([[1.0, 2.0], [0.0, 1.0]], r"array 'first/cov' is not symmetric"),
    ([[-1.0, 0.0], [0.0, -2.0]], r"array 'first/cov' has eigenvalue -2 \(largest -1\)"),
])
def test_a_first_frame_covariance_that_is_not_one_is_refused(tmp_path, cov, match):
    path = edited(tmp_path / "first.npz", first__index=np.array([7, 8]),
                  first__mean=np.zeros(2), first__cov=np.array(cov))
    refused(path, match)


def test_a_first_frame_covariance_that_is_one_loads(tmp_path):
    path = edited(tmp_path / "ok.npz", first__index=np.array([7, 8]), first__mean=np.zeros(2),
                  first__cov=np.array([[1.0, 1.0], [1.0, 1.0]]))  # singular: a covariance
    assert load(path).first_cov.shape == (2, 2)


@pytest.mark.parametrize("index, match", [
    ([7, 7], "lists a config entry twice"), ([7, 10 ** 6], "must index config entries")])
def test_first_frame_indices_are_distinct_config_entries(tmp_path, index, match):
    path = edited(tmp_path / "idx.npz", first__index=np.array(index), first__mean=np.zeros(2),
                  first__cov=np.eye(2))
    refused(path, rf"array 'first/index' {match}")


def test_a_negative_noise_variance_is_refused(tmp_path):
    noise = array("u3/c0/noise").copy()
    noise[0] = -1e-6
    refused(edited(tmp_path / "noise.npz", u3__c0__noise=noise), r"u3/c0/noise must be >= 0")
