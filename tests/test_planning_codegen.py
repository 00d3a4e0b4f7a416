"""planner.codegen: the NLP's functions from generated, compiled code; its cache and its fallback."""
from __future__ import annotations

import logging
import shutil

import casadi as ca
import numpy as np
import pytest
from test_planning import GOLDEN, golden_scene, plan_for

from tendency.errors import ConfigError
from tendency.planning import codegen
from tendency.planning.config import PlannerConfig
from tendency.planning.nmpc import Rung, TendencyPlanner

HAVE_COMPILER = shutil.which(codegen.compiler()) is not None


def tiny_solver():
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
    nlp = {"x": x, "p": p, "f": (x[0] - p) ** 2 + ca.sin(x[1]) ** 2, "g": x[0] + x[1]}
    return ca.nlpsol("tiny", "ipopt", nlp, opts), opts


def test_planner_config__codegen_takes_none_or_jit():
    assert PlannerConfig().codegen == "none"
    with pytest.raises(ConfigError, match=r"planner.codegen: 'fast'; allowed: none, jit"):
        PlannerConfig(codegen="fast")


@pytest.mark.skipif(not HAVE_COMPILER, reason="no C compiler")
def test_compiled_library__is_built_once_and_then_loaded_from_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path))
    solver, opts = tiny_solver()
    library = codegen.compiled_library(solver, "tiny")
    assert library.parent == tmp_path and library.is_file()

    def no_compiling(*args, **kwargs):
        raise AssertionError("compiled again")

    monkeypatch.setattr(codegen.subprocess, "run", no_compiling)
    assert codegen.compiled_library(solver, "tiny") == library
    compiled, ok = codegen.compiled_solver(solver, "tiny", opts)
    assert ok
    for s in (solver, compiled):
        sol = s(x0=[1, 1], p=0.5, lbg=1, ubg=1)
        assert s.stats()["return_status"] == "Solve_Succeeded"
    np.testing.assert_allclose(np.asarray(compiled(x0=[1, 1], p=0.5, lbg=1, ubg=1)["x"]).ravel(),
                               np.asarray(sol["x"]).ravel(), atol=1e-12)


@pytest.mark.skipif(shutil.which("false") is None, reason="no 'false' command")
def test_compiled_solver__a_failing_compiler_falls_back_with_a_warning(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path))
    monkeypatch.setenv(codegen.COMPILER_ENV, "false")  # exists, exits 1
    solver, opts = tiny_solver()
    with caplog.at_level(logging.WARNING, logger=codegen.__name__):
        same, ok = codegen.compiled_solver(solver, "tiny", opts)
    assert same is solver and not ok and "'false' failed on tiny" in caplog.text
    assert not list(tmp_path.iterdir())  # no half-built library left behind


def test_jit__without_a_compiler_falls_back_to_the_uncompiled_solver(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path))  # empty cache: nothing to load
    monkeypatch.setenv(codegen.COMPILER_ENV, "no-such-c-compiler")
    with caplog.at_level(logging.WARNING, logger=codegen.__name__):
        planner = TendencyPlanner(PlannerConfig(solver="ipopt", codegen="jit"))
    assert not planner.compiled
    assert "no C compiler 'no-such-c-compiler' found" in caplog.text and "uncompiled solver" in caplog.text
    assert not list(tmp_path.glob("*.so"))
    result, _ = plan_for(planner, golden_scene(), 0.7)
    golden = np.load(GOLDEN)
    assert result.rung == Rung.NOMINAL
    np.testing.assert_allclose(result.states, golden["states"], atol=2e-2)


@pytest.mark.skipif(not HAVE_COMPILER, reason="no C compiler")
def test_jit__reproduces_the_golden_plan():
    # the user's cache: compiled (about a minute) on the first run only, then loaded
    planner = TendencyPlanner(PlannerConfig(solver="ipopt", codegen="jit"))
    assert planner.compiled
    result, _ = plan_for(planner, golden_scene(), 0.7)
    golden = np.load(GOLDEN)
    assert result.rung == Rung.NOMINAL
    np.testing.assert_allclose(result.states, golden["states"], atol=2e-2)
    # IPOPT at its default tolerance, as in test_planning.test_plan__matches_golden_solution
    np.testing.assert_allclose(result.controls, golden["controls"], atol=5e-3)
