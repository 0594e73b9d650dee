"""The C and Fortran examples (examples/c_api, examples/fortran_api) call the shipped ONNX closure
through the onnxruntime C API and print the numbers ``load_closure().evaluate`` gives, to float32
precision, refusing the inputs it refuses.

What they need and pip does not bring -- onnxruntime's C header, a Fortran compiler -- their build
scripts fetch from Debian's archive (examples/c_api/fetch_deps.sh: a private apt configuration,
``apt-get download``, ``dpkg-deb -x`` into build/debian; nothing installed, the system's apt
sources untouched), so these tests run wherever the archive is reachable, CI included.  Where
the fetch itself fails (no network, not Debian) they fail under CI and are skipped elsewhere,
with the fetch's message as the reason.
"""
from __future__ import annotations

import copy

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bedsorting.closure import INPUT_NAMES, OUTPUT_NAMES, OnnxClosure, default_model_path, load_closure

ROOT = Path(__file__).resolve().parents[1]
BUILD = {"C": ROOT / "examples" / "c_api" / "build.sh", "Fortran": ROOT / "examples" / "fortran_api" / "build.sh"}
FETCH_FAILED = 3          # build.sh: header, library or compiler not found or not fetched
EPS32 = float(np.finfo(np.float32).eps)
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def _build(language: str, out: Path) -> Path:
    env = dict(os.environ, PYTHON=sys.executable, CFLAGS="-Werror", FFLAGS="-Werror")
    proc = subprocess.run(["bash", str(BUILD[language]), str(out)], capture_output=True, text=True, env=env,
                          timeout=600)
    if proc.returncode == FETCH_FAILED and not IN_CI:
        pytest.skip(f"{BUILD[language].relative_to(ROOT)} could not fetch what it needs: {proc.stderr.strip()}")
    assert proc.returncode == 0, f"{BUILD[language]} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return out


@pytest.fixture(scope="module")
def programs(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("closure_programs")
    return {"C": _build("C", out / "closure_demo"), "Fortran": _build("Fortran", out / "closure_demo_f")}


@pytest.fixture(scope="module")
def closure() -> OnnxClosure:
    assert default_model_path().is_file(), "the package ships no default_closure.onnx to call from C"
    shipped = load_closure()
    assert isinstance(shipped, OnnxClosure)
    return shipped


def _nodes(valid_ranges) -> np.ndarray:
    """float32 nodes over the closure's valid ranges: the 2**7 corners of the box of ranges and
    256 seeded uniform draws (fine fractions drawn towards 0, so that both saturated layers,
    zeta = inf, and open ones occur)."""
    lo = np.array([valid_ranges[n][0] for n in INPUT_NAMES])
    hi = np.array([valid_ranges[n][1] for n in INPUT_NAMES])
    corners = np.array([[hi[i] if (c >> i) & 1 else lo[i] for i in range(7)] for c in range(2 ** 7)])
    u = np.random.default_rng(20240613).random((256, 7))
    u[:, 5:] **= 3
    nodes = np.vstack([corners, lo + u * (hi - lo)]).astype(np.float32)
    # rounding to float32 may step just outside a bound (0.0231755424 < 0.023175542406...): step back in
    below, above = nodes < lo, nodes > hi
    nodes[below] = np.nextafter(nodes, np.float32(np.inf))[below]
    nodes[above] = np.nextafter(nodes, np.float32(-np.inf))[above]
    return nodes


def _write_table(path: Path, nodes: np.ndarray) -> Path:
    # 17 significant digits of each float32 value: read back as exactly that float32 (no double rounding)
    lines = ["# " + " ".join(INPUT_NAMES)] + [" ".join(repr(float(v)) for v in row) for row in nodes]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _run(program: Path, *args, cwd=None) -> subprocess.CompletedProcess:
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin")}   # no LD_LIBRARY_PATH: the rpath must do
    return subprocess.run([str(program), str(default_model_path()), *map(str, args)], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=120)


def _rows(stdout: str) -> tuple[np.ndarray, np.ndarray]:
    rows = [line.split() for line in stdout.splitlines() if line.split() and line.split()[0].isdigit()]
    assert [int(r[0]) for r in rows] == list(range(len(rows)))
    values = np.array([[float(x) for x in r[1:]] for r in rows])   # C prints inf, Fortran Infinity
    assert values.shape[1] == len(INPUT_NAMES) + len(OUTPUT_NAMES)
    return values[:, :7].astype(np.float32), values[:, 7:].astype(np.float32)


@pytest.mark.parametrize("language", ["C", "Fortran"])
def test_program_matches_the_python_closure_to_float32_precision(language, programs, closure, tmp_path):
    nodes = _nodes(closure.valid_ranges)
    proc = _run(programs[language], _write_table(tmp_path / "nodes.txt", nodes))
    assert proc.returncode == 0, proc.stderr
    assert f"bedsorting.contract_version = {closure.metadata['bedsorting.contract_version']}" in proc.stdout
    echoed, out = _rows(proc.stdout)
    np.testing.assert_array_equal(echoed, nodes)   # the program read exactly these float32 inputs
    # the ONNX graph itself: the blend toward free sifting below the metadata's
    # bedsorting.free_sifting_edge and the surface's passage scaled to none toward its
    # bedsorting.no_entry_edge (docs/design.md section 2) are the caller's, as the two-layer
    # split with kappa is (examples/c_api/bedsorting_closure.h)
    graph = copy.copy(closure)
    graph.free_sifting_edge = 0.0
    graph.no_entry_edge = 0.0
    ref = graph.evaluate(**{name: nodes[:, i].astype(np.float64) for i, name in enumerate(INPUT_NAMES)})
    for j, name in enumerate(OUTPUT_NAMES):
        expected, got = ref[name], out[:, j].astype(np.float64)
        saturated = np.isinf(expected)
        np.testing.assert_array_equal(np.isinf(got), saturated, err_msg=f"{language} {name}: inf pattern")
        assert np.all(np.isfinite(got[~saturated])), f"{language} {name}: NaN"
        relative = np.abs(got[~saturated] - expected[~saturated]) / np.abs(expected[~saturated])
        assert relative.max(initial=0.0) <= 4 * EPS32, f"{language} {name}: max relative difference {relative.max()}"
    assert np.isinf(ref["zeta_surface"]).any() and np.isfinite(ref["zeta_surface"]).any()


@pytest.mark.parametrize("language", ["C", "Fortran"])
def test_program_refuses_what_the_python_closure_refuses(language, programs, closure, tmp_path):
    nodes = _nodes(closure.valid_ranges)[:3].copy()
    nodes[1, 5] = 0.995                                   # beta_surface above its range [0, 0.99]
    with pytest.raises(ValueError, match="beta_surface"):
        closure.evaluate(**{name: nodes[:, i].astype(np.float64) for i, name in enumerate(INPUT_NAMES)})
    proc = _run(programs[language], _write_table(tmp_path / "bad.txt", nodes))
    assert proc.returncode == 1
    assert "beta_surface at node 1" in proc.stderr and "[0, 0.99]" in proc.stderr, proc.stderr
    nodes[1, 5] = np.nan                                  # NaN is outside every range
    proc = _run(programs[language], _write_table(tmp_path / "nan.txt", nodes))
    assert proc.returncode == 1 and "beta_surface at node 1" in proc.stderr, proc.stderr


@pytest.mark.parametrize("language", ["C", "Fortran"])
def test_program_starts_from_any_folder_through_origin(language, programs, tmp_path):
    """The wheel ships libonnxruntime.so.1.N.M, the soname is libonnxruntime.so.1: the build puts
    that link beside the program, found through an $ORIGIN rpath (before, the program exited 127)."""
    moved = tmp_path / "moved"
    moved.mkdir()
    program = Path(shutil.copy2(programs[language], moved))
    for link in programs[language].parent.glob("libonnxruntime.so*"):
        (moved / link.name).symlink_to(os.readlink(link))
    proc = _run(program, cwd=tmp_path)                    # the three built-in nodes
    assert proc.returncode == 0, proc.stderr
    _, out = _rows(proc.stdout)
    assert out.shape == (3, 4) and np.isinf(out[2, 0]) and np.isfinite(out[:2]).all()


@pytest.mark.parametrize("language", ["C", "Fortran"])
def test_program_names_a_file_that_is_no_closure(language, programs, tmp_path):
    bogus = tmp_path / "not_a_model.onnx"
    bogus.write_bytes(b"not an onnx file")
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin")}
    proc = subprocess.run([str(programs[language]), str(bogus)], capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 1 and "not_a_model.onnx" in proc.stderr, proc.stderr


def test_build_script_refuses_cleanly_without_a_header(tmp_path):
    env = dict(os.environ, ORT_INCLUDE_DIR=str(tmp_path), PYTHON=sys.executable)   # a folder without the header
    out = subprocess.run(["bash", str(BUILD["C"]), str(tmp_path / "demo")], capture_output=True, text=True, env=env)
    assert out.returncode == FETCH_FAILED and "onnxruntime_c_api.h not found" in out.stderr
    assert not (tmp_path / "demo").exists()
