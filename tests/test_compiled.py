"""Compiled CasADi functions: the same values as CasADi's own evaluation, cached, and a
plain fallback without a C compiler."""

import numpy as np

from groundstation import compiled as compiled_mod
from groundstation.compiled import Pointwise, compiled
from groundstation.model import PayloadModel, PayloadParams


def _points(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    params = PayloadParams()
    x = rng.normal(0.0, 0.2, (n, 12))
    u = params.hover_input() + rng.normal(0.0, 0.1, (n, params.input_size))
    return x, u


def test_pointwise_jacobians_equal_casadi_at_every_point(tmp_path, monkeypatch):
    monkeypatch.setenv("GROUNDSTATION_CACHE", str(tmp_path))
    model = PayloadModel(PayloadParams())
    x, u = _points(300)  # more than two chunks, the last one partial
    f_x, f_u = Pointwise(model.jacobians, chunk=128)(x, u)
    assert f_x.shape == (300, 12, 12) and f_u.shape == (300, 12, 8)
    for k in (0, 127, 128, 299):
        a, b = model.jacobians(x[k], u[k])
        assert np.array_equal(f_x[k], np.asarray(a))
        assert np.array_equal(f_u[k], np.asarray(b))
    libraries = list((tmp_path / "casadi").glob("*.so"))
    assert len(libraries) == 1
    # a second build loads the same library instead of compiling again
    stamp = libraries[0].stat().st_mtime_ns
    again = Pointwise(model.jacobians, chunk=128)(x, u)
    assert np.array_equal(again[0], f_x)
    assert libraries[0].stat().st_mtime_ns == stamp
    assert len(list((tmp_path / "casadi").iterdir())) == 1  # no temporary left behind


def test_without_a_compiler_the_function_is_used_as_it_is(tmp_path, monkeypatch):
    monkeypatch.setenv("GROUNDSTATION_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled_mod, "c_compiler", lambda: None)
    model = PayloadModel(PayloadParams())
    assert compiled(model.jacobians) is model.jacobians
    x, u = _points(5, seed=1)
    f_x, _ = Pointwise(model.jacobians, chunk=4)(x, u)
    assert np.array_equal(f_x[4], np.asarray(model.jacobians(x[4], u[4])[0]))
    assert not (tmp_path / "casadi").exists()


def test_a_failing_compiler_falls_back(tmp_path, monkeypatch):
    monkeypatch.setenv("GROUNDSTATION_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled_mod, "c_compiler", lambda: "false")  # exits 1
    model = PayloadModel(PayloadParams())
    assert compiled(model.jacobians) is model.jacobians
    assert not list((tmp_path / "casadi").glob("*"))
