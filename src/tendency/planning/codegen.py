"""Generated, compiled code for the NMPC's functions (``planner.codegen: jit``).

The C code of the NLP's functions (cost, constraints, their derivatives and the Lagrangian's Hessian) is
generated with CasADi, compiled once with the system C compiler into a shared library, and IPOPT evaluates
them from that library instead of CasADi's virtual machine. The library is cached under
``$TENDENCY_CACHE_DIR`` (default ``~/.cache/tendency``), named by a hash of the generated code, the compiler
flags and the CasADi version, so every process that builds the same planner (each evaluation, each training
env) loads it instead of compiling again. ``$TENDENCY_CC`` names the compiler (default ``cc``).

Where no compiler is found, compiling fails or the library does not load, a warning is logged and the
uncompiled solver is used: ``jit`` is an optimisation, never a requirement.
"""
from __future__ import annotations

import hashlib
import logging
import os
import pathlib
import shutil
import subprocess
import tempfile

import casadi as ca

log = logging.getLogger(__name__)

CACHE_ENV = "TENDENCY_CACHE_DIR"
COMPILER_ENV = "TENDENCY_CC"
DEFAULT_COMPILER = "cc"
# Plain IEEE arithmetic (no -ffast-math), so the compiled functions compute what CasADi's virtual machine does.
FLAGS = ("-O2", "-fPIC", "-shared")
COMPILE_TIMEOUT_S = 900


class CodegenUnavailable(RuntimeError):
    """Generated code cannot be compiled or loaded here."""


def cache_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get(CACHE_ENV) or pathlib.Path.home() / ".cache" / "tendency")


def compiler() -> str:
    return os.environ.get(COMPILER_ENV) or DEFAULT_COMPILER


def compiled_solver(solver: ca.Function, name: str, opts: dict) -> tuple[ca.Function, bool]:
    """``solver`` (an IPOPT ``nlpsol`` built from SX) re-created on compiled code, and whether that worked;
    otherwise ``solver`` itself, with a logged warning."""
    try:
        library = compiled_library(solver, name)
        return ca.nlpsol(name, "ipopt", str(library), opts), True
    except (CodegenUnavailable, OSError, RuntimeError) as exc:
        log.warning("planner.codegen=jit: %s; using the uncompiled solver", exc)
        return solver, False


def compiled_functions(functions: tuple[ca.Function, ...], name: str) -> tuple[tuple[ca.Function, ...], bool]:
    """``functions`` (plain CasADi functions, e.g. the SQP's) loaded from one compiled library, and whether that
    worked; otherwise the functions themselves, with a logged warning."""
    try:
        gen = ca.CodeGenerator(f"{name}.c")
        for fn in functions:
            gen.add(fn)
        library = compiled_source(gen.dump(), name)
        return tuple(ca.external(fn.name(), str(library)) for fn in functions), True
    except (CodegenUnavailable, OSError, RuntimeError) as exc:
        log.warning("planner.codegen=jit: %s; using the uncompiled functions", exc)
        return functions, False


def generated_code(solver: ca.Function, name: str) -> str:
    """C source of ``solver``'s NLP (the functions ``nlp``, ``nlp_f``, ``nlp_g``, ``nlp_grad_f``, ...)."""
    gen = ca.CodeGenerator(f"{name}.c")
    gen.add(solver.oracle())
    for fname in solver.get_function():
        gen.add(solver.get_function(fname))
    return gen.dump()


def compiled_library(solver: ca.Function, name: str) -> pathlib.Path:
    """Path of the shared library with ``solver``'s NLP functions, compiled now unless already cached."""
    return compiled_source(generated_code(solver, name), name)


def compiled_source(source: str, name: str) -> pathlib.Path:
    """Path of the shared library compiled from C ``source``, compiled now unless already cached."""
    key = hashlib.sha256("\0".join([ca.__version__, *FLAGS, source]).encode()).hexdigest()[:20]
    library = cache_dir() / f"{name}_{key}.so"
    if library.is_file():
        return library
    cc = compiler()
    exe = shutil.which(cc)
    if exe is None:
        raise CodegenUnavailable(f"no C compiler '{cc}' found (set {COMPILER_ENV})")
    try:
        library.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=library.parent, prefix=".build-") as tmp:
            src = pathlib.Path(tmp) / f"{name}.c"
            src.write_text(source)
            out = pathlib.Path(tmp) / library.name
            log.info("compiling %s (%d kB of C) into %s", name, len(source) // 1000, library)
            done = subprocess.run([exe, *FLAGS, str(src), "-o", str(out), "-lm"], capture_output=True, text=True,
                                  timeout=COMPILE_TIMEOUT_S)
            if done.returncode != 0:
                raise CodegenUnavailable(f"'{cc}' failed on {name}: {done.stderr.strip()[-300:]}")
            os.replace(out, library)  # atomic: a concurrent process sees the whole library or none
    except (OSError, subprocess.SubprocessError) as exc:
        raise CodegenUnavailable(f"cannot compile {name} into {library.parent}: {exc}") from exc
    return library
