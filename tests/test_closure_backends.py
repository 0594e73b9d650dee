"""The closure contract (docs/design.md section 2): CuiClosure, OnnxClosure on a model built here
with the onnx helper API, load_closure, and input validation."""
import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest

from bedsorting.closure import (CONTRACT_VERSION, INPUT_NAMES, OUTPUT_NAMES, Closure, CuiClosure, OnnxClosure,
                                load_closure, physics)

onnx = pytest.importorskip("onnx", reason="the onnx package builds the test model (test extra)")
from onnx import TensorProto, helper  # noqa: E402

BASE = dict(size_ratio=0.2, gravel_porosity=0.4, fine_porosity=0.4, gravel_gsd_sigma=1.0,
            fine_gsd_sigma=1.0, beta_surface=0.05, beta_subsurface=0.01)
RANGES = {"size_ratio": [0.05, 0.5], "gravel_porosity": [0.3, 0.5], "fine_porosity": [0.3, 0.5],
          "gravel_gsd_sigma": [1.0, 2.0], "fine_gsd_sigma": [1.0, 2.5], "beta_surface": [0.0, 0.9],
          "beta_subsurface": [0.0, 0.9]}
# the test model: f_n = sigmoid((MID - s) / W), zeta0* = Z0 per layer, phi = PHI per layer
MID, W = 0.37, 0.012
Z0 = {"surface": 0.8, "subsurface": 0.3}
PHI = {"surface": 1.5, "subsurface": 0.7}


def build_contract_model(path, *, metadata=True, rename_input=None, version=CONTRACT_VERSION, ranges=None,
                         replace=None, extra_metadata=None):
    """Eqs. 1-4 as ONNX graph ops, written with onnx.helper (independent of our physics code).

    ``replace``: {output name: function(names, original) -> list of nodes computing that output}
    builds a model that follows the contract's form but returns other values (the original
    output is still computed, under the name ``original``)."""
    names = list(INPUT_NAMES)
    if rename_input:
        names[names.index(rename_input)] = rename_input + "_x"
    inputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["batch"]) for n in names]
    outputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["batch"]) for n in OUTPUT_NAMES]
    c = lambda name, v: helper.make_node("Constant", [], [name], value=helper.make_tensor(name, TensorProto.FLOAT, [], [v]))  # noqa: E731
    s, pg, pf = names[0], names[1], names[2]
    nodes = [c("one", 1.0), c("mid", MID), c("w", W), c("inf", float("inf")),
             helper.make_node("Sub", ["mid", s], ["t0"]), helper.make_node("Div", ["t0", "w"], ["t1"]),
             helper.make_node("Sigmoid", ["t1"], ["fn"]),
             helper.make_node("Sub", ["one", pf], ["one_m_pf"]), helper.make_node("Mul", ["one_m_pf", pg], ["num"]),
             helper.make_node("Mul", [pf, pg], ["pfpg"]), helper.make_node("Sub", ["one", "pfpg"], ["den"]),
             helper.make_node("Div", ["num", "den"], ["bs0"])]
    for layer, beta in (("surface", names[5]), ("subsurface", names[6])):
        nodes += [c(f"z0_{layer}", Z0[layer]), c(f"phi_{layer}", PHI[layer]),
                  helper.make_node("Mul", ["bs0", "fn"], [f"beta_sat_{layer}"]),
                  helper.make_node("Div", [beta, f"beta_sat_{layer}"], [f"x_{layer}"]),
                  helper.make_node("Sub", ["one", f"x_{layer}"], [f"omx_{layer}"]),
                  helper.make_node("Div", [f"x_{layer}", f"omx_{layer}"], [f"r_{layer}"]),
                  helper.make_node("Mul", [f"phi_{layer}", f"r_{layer}"], [f"e_{layer}"]),
                  helper.make_node("Exp", [f"e_{layer}"], [f"ex_{layer}"]),
                  helper.make_node("Mul", [f"z0_{layer}", f"ex_{layer}"], [f"zr_{layer}"]),
                  helper.make_node("GreaterOrEqual", [f"x_{layer}", "one"], [f"sat_{layer}"]),
                  helper.make_node("Where", [f"sat_{layer}", "inf", f"zr_{layer}"], [f"zeta_{layer}"])]
    for output, make in (replace or {}).items():
        for node in nodes:
            node.input[:] = [n + "_orig" if n == output else n for n in node.input]
            node.output[:] = [n + "_orig" if n == output else n for n in node.output]
        nodes += make(names, output + "_orig")
    graph = helper.make_graph(nodes, "test_closure", inputs, outputs)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    if metadata:
        helper.set_model_props(model, {"bedsorting.contract_version": version,
                                       "bedsorting.valid_ranges": json.dumps(RANGES if ranges is None else ranges),
                                       **(extra_metadata or {})})
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(path))
    return path


def reference(inputs):
    """The test model's closure in float64, from the physics module."""
    fn = 1.0 / (1.0 + np.exp(-(MID - inputs["size_ratio"]) / W))
    out = {}
    for layer in ("surface", "subsurface"):
        bs = physics.saturation_fine_fraction(inputs["gravel_porosity"], inputs["fine_porosity"], fn)
        out[f"beta_sat_{layer}"] = bs
        out[f"zeta_{layer}"] = physics.trapping_coefficient(inputs[f"beta_{layer}"], bs, Z0[layer], PHI[layer])
    return out


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return build_contract_model(tmp_path_factory.mktemp("onnx") / "closure.onnx")


def random_inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    return {"size_ratio": rng.uniform(0.05, 0.5, n), "gravel_porosity": rng.uniform(0.3, 0.5, n),
            "fine_porosity": rng.uniform(0.3, 0.5, n), "gravel_gsd_sigma": rng.uniform(1, 2, n),
            "fine_gsd_sigma": rng.uniform(1, 2.5, n), "beta_surface": rng.uniform(0, 0.2, n),
            "beta_subsurface": rng.uniform(0, 0.2, n)}


def test_onnx_closure_matches_eqs_1_4_in_float32(model_path):
    clo = OnnxClosure(model_path, chunk_rows=37)  # many chunks, with a ragged last one
    assert isinstance(clo, Closure)
    x = random_inputs(1000)
    out = clo.evaluate(**x)
    ref = reference(x)
    for name in OUTPUT_NAMES:
        assert out[name].dtype == np.float64 and out[name].shape == (1000,)
    for layer in ("surface", "subsurface"):
        x_ratio = x[f"beta_{layer}"] / ref[f"beta_sat_{layer}"]
        np.testing.assert_allclose(out[f"beta_sat_{layer}"], ref[f"beta_sat_{layer}"], rtol=2e-5, atol=1e-6)
        # away from saturation float32 carries zeta to ~1e-4 (the x ratio amplifies the rounding); close to it zeta is ill-conditioned
        # (d ln zeta / dx = phi / (1 - x)^2) and beyond it both are infinite
        ok = x_ratio < 0.9
        assert ok.sum() > 500
        np.testing.assert_allclose(out[f"zeta_{layer}"][ok], ref[f"zeta_{layer}"][ok], rtol=1e-4)
        assert np.all(np.isinf(out[f"zeta_{layer}"][x_ratio >= 1.0001]))


def test_onnx_closure_broadcasts_and_reports_saturation(model_path):
    clo = OnnxClosure(model_path)
    bs = reference({k: np.asarray(v, float) for k, v in BASE.items()})["beta_sat_surface"]
    out = clo.evaluate(**{**BASE, "beta_surface": np.array([[0.0], [float(bs) * 0.999], [0.89]])},)
    assert out["zeta_surface"].shape == (3, 1)
    assert out["zeta_surface"][0, 0] == pytest.approx(Z0["surface"], rel=1e-6)
    assert np.isinf(out["zeta_surface"][2, 0])


def test_onnx_closure_checks_the_contract_on_load(tmp_path):
    with pytest.raises(ValueError, match="contract_version"):
        OnnxClosure(build_contract_model(tmp_path / "a.onnx", metadata=False))
    with pytest.raises(ValueError, match="fine_porosity"):
        OnnxClosure(build_contract_model(tmp_path / "b.onnx", rename_input="fine_porosity"))
    with pytest.raises(ValueError, match="not compatible"):
        OnnxClosure(build_contract_model(tmp_path / "c.onnx", version="2.0"))
    with pytest.raises(FileNotFoundError):
        OnnxClosure(tmp_path / "missing.onnx")


def test_onnx_valid_ranges_come_from_metadata(model_path):
    clo = OnnxClosure(model_path)
    assert clo.valid_ranges["size_ratio"] == (0.05, 0.5)
    with pytest.raises(ValueError, match=r"size_ratio: 1 of 2 entries .*\[0.05, 0.5\]"):
        clo.evaluate(**{**BASE, "size_ratio": [0.2, 0.7]})
    out = clo.evaluate(**{**BASE, "size_ratio": [0.5, 0.7]}, out_of_range="clip")
    assert out["beta_sat_surface"][0] == out["beta_sat_surface"][1]


@pytest.mark.parametrize("name,value,text", [
    ("size_ratio", 0.0, r"size_ratio: 1 of 3 entries outside the valid range \(0, inf\)"),
    ("size_ratio", -0.1, r"size_ratio: 1 of 3"),
    ("gravel_porosity", -0.2, r"gravel_porosity: 1 of 3 entries outside the valid range \[0, 1\)"),
    ("fine_porosity", 1.0, r"fine_porosity: 1 of 3 .*\[0, 1\)"),
    ("beta_surface", 1.0, r"beta_surface: 1 of 3 .*\[0, 1\)"),
    ("beta_subsurface", -1e-9, r"beta_subsurface: 1 of 3"),
    ("gravel_porosity", np.nan, r"gravel_porosity: 1 of 3 .*NaN counts"),
])
def test_bad_physical_input_names_input_range_and_count(name, value, text):
    x = {k: np.full(3, v) for k, v in BASE.items()}
    x[name][1] = value
    with pytest.raises(ValueError, match=text):
        CuiClosure().evaluate(**x)
    with pytest.raises(ValueError, match=name):  # never clipped: physics, not fit
        CuiClosure().evaluate(**x, out_of_range="clip")


def test_cui_closure_from_file_and_bad_parameters(tmp_path):
    p = copy.deepcopy(CuiClosure().parameters)
    p["layers"]["surface"]["phi"] = 0.0
    path = tmp_path / "cui.json"
    path.write_text(json.dumps(p))
    clo = load_closure(path)
    assert isinstance(clo, CuiClosure)
    out = clo.evaluate(**{**BASE, "beta_surface": [0.0, 0.1]})
    assert out["zeta_surface"][0] == out["zeta_surface"][1]  # phi = 0: no clogging
    p["layers"]["subsurface"]["bridging_width"] = 0.0
    with pytest.raises(ValueError, match="layers.subsurface.bridging_width"):
        CuiClosure(p)
    del p["valid_ranges"]["fine_gsd_sigma"]
    with pytest.raises(ValueError, match="fine_gsd_sigma"):
        CuiClosure(p)


def test_load_closure_variants(model_path):
    assert isinstance(load_closure("cui"), CuiClosure)
    assert isinstance(load_closure(str(model_path)), OnnxClosure)
    assert isinstance(load_closure(), Closure)
    with pytest.raises(ValueError, match="neither"):
        load_closure("fortran")


def test_unknown_and_missing_inputs_are_named():
    from bedsorting.closure import check_inputs
    with pytest.raises(ValueError, match="missing closure inputs: beta_subsurface"):
        check_inputs({k: v for k, v in BASE.items() if k != "beta_subsurface"}, RANGES)
    with pytest.raises(ValueError, match="unknown closure inputs: porosity"):
        check_inputs({**BASE, "porosity": 0.3}, RANGES)


# ---------------------------------------------------------------- closure outputs (issue 13 item 7)
def constant_output(name, value):
    """An output equal to ``value`` at every row: size_ratio * 0 + value (NaN: 0 / 0)."""
    def make(names, original):
        value_node = (helper.make_node("Div", [f"{name}_zero", f"{name}_zero"], [f"{name}_c"]) if np.isnan(value)
                      else helper.make_node("Constant", [], [f"{name}_c"],
                                            value=helper.make_tensor(f"{name}_cv", TensorProto.FLOAT, [], [value])))
        return [helper.make_node("Constant", [], [f"{name}_zero"],
                                 value=helper.make_tensor(f"{name}_zv", TensorProto.FLOAT, [], [0.0])),
                value_node,
                helper.make_node("Mul", [names[0], f"{name}_zero"], [f"{name}_z"]),
                helper.make_node("Add", [f"{name}_z", f"{name}_c"], [name])]
    return {name: make}


@pytest.mark.parametrize("name, value, text", [
    ("zeta_surface", float("nan"), r"zeta_surface: .*\[0, inf\]"),
    ("zeta_subsurface", -0.5, r"zeta_subsurface: .*\[0, inf\]"),
    ("beta_sat_surface", 1.2, r"beta_sat_surface: .*\[0, 1\)"),
    ("beta_sat_subsurface", float("inf"), r"beta_sat_subsurface: .*\[0, 1\)"),
    ("beta_sat_surface", -0.01, r"beta_sat_surface"),
])
def test_onnx_closure_with_inadmissible_outputs_is_refused_on_load(tmp_path, name, value, text):
    path = build_contract_model(tmp_path / "bad.onnx", replace=constant_output(name, value))
    with pytest.raises(ValueError, match="refused: on valid inputs the closure returns inadmissible outputs") as info:
        OnnxClosure(path)
    assert re.search(text, str(info.value)) and "bad.onnx" in str(info.value)


def test_onnx_closure_infinite_zeta_is_admissible(tmp_path):
    path = build_contract_model(tmp_path / "sealed.onnx", replace=constant_output("zeta_surface", float("inf")))
    assert np.all(np.isinf(OnnxClosure(path).evaluate(**BASE)["zeta_surface"]))


def nan_window(names, original):
    """zeta_surface = original + sqrt(|s - 0.2| - 0.01): NaN for 0.19 < d/D < 0.21 only, which
    the probe's grid (0.05, 0.275, 0.5) does not see."""
    c = lambda name, v: helper.make_node("Constant", [], [name], value=helper.make_tensor(name, TensorProto.FLOAT, [], [v]))  # noqa: E731
    return [c("w_mid", 0.2), c("w_half", 0.01),
            helper.make_node("Sub", [names[0], "w_mid"], ["w_d"]), helper.make_node("Abs", ["w_d"], ["w_a"]),
            helper.make_node("Sub", ["w_a", "w_half"], ["w_e"]), helper.make_node("Sqrt", ["w_e"], ["w_r"]),
            helper.make_node("Add", [original, "w_r"], ["zeta_surface"])]


def test_onnx_outputs_checked_on_every_evaluate(tmp_path):
    clo = OnnxClosure(build_contract_model(tmp_path / "window.onnx", replace={"zeta_surface": nan_window}))
    assert np.all(np.isfinite(clo.evaluate(**{**BASE, "size_ratio": [0.1, 0.3]})["zeta_surface"]))
    with pytest.raises(ValueError, match=r"window.onnx.*zeta_surface: 1 of 3 entries .*nan at flat index 1"):
        clo.evaluate(**{**BASE, "size_ratio": [0.1, 0.2, 0.3]})
    # chunked and threaded: the flat index is that of the whole batch
    clo = OnnxClosure(tmp_path / "window.onnx", chunk_rows=4)
    s = np.full(50, 0.1)
    s[37] = 0.2
    with pytest.raises(ValueError, match=r"zeta_surface: .*flat index 37"):
        clo.evaluate(**{**BASE, "size_ratio": s})


def test_component_refuses_a_step_on_inadmissible_closure_outputs(tmp_path):
    from landlab import RasterModelGrid

    from bedsorting.components import FineSedimentInfiltrator

    clo = OnnxClosure(build_contract_model(tmp_path / "window.onnx", replace={"zeta_surface": nan_window}))
    grid = RasterModelGrid((3, 5))
    grid.add_full("fine_sediment__supply_flux", 1e-6, at="node")
    fine = grid.add_full("fine_sediment__diameter", 0.001, at="node")
    comp = FineSedimentInfiltrator(grid, gravel_diameter=0.01, closure=clo)
    comp.run_one_step(60.0)
    before = {name: grid.at_node[name].copy() for name in grid.at_node}
    fine[7] = 0.002  # d/D = 0.2 at one node: the closure returns NaN there
    with pytest.raises(ValueError, match="zeta_surface"):
        comp.run_one_step(60.0)
    for name, values in before.items():
        if name != "fine_sediment__diameter":
            np.testing.assert_array_equal(grid.at_node[name], values, err_msg=name)


@pytest.mark.parametrize("bad, text", [
    ({"size_ratio": [float("nan"), 0.5]}, r"size_ratio.*NaN"),
    ({"beta_surface": [0.5, 0.1]}, r"beta_surface.*empty"),
    ({"gravel_porosity": [1.5, 2.0]}, r"gravel_porosity.*outside the physical range"),
    ({"fine_porosity": ["a", 0.5]}, r"fine_porosity"),
])
def test_valid_ranges_with_nan_or_empty_are_refused_on_load(tmp_path, bad, text):
    ranges = {**RANGES, **bad}
    with pytest.raises(ValueError, match=text):
        OnnxClosure(build_contract_model(tmp_path / "ranges.onnx", ranges=ranges))
    p = copy.deepcopy(CuiClosure().parameters)
    p["valid_ranges"].update(bad)
    with pytest.raises(ValueError, match=text):
        CuiClosure(p)


# ---------------------------------------------------------------- odd inputs (issue 13 item 9)
@pytest.fixture(scope="module")
def both_backends(model_path):
    return {"cui": CuiClosure(), "onnx": OnnxClosure(model_path)}


@pytest.mark.parametrize("name, value", [("size_ratio", "abc"), ("size_ratio", "0.2"),
                                         ("beta_surface", ["0.1", "0.2"]), ("fine_porosity", b"0.4"),
                                         ("gravel_porosity", np.array([0.4, "x"], dtype=object)),
                                         ("beta_subsurface", 0.1 + 0.2j)])
def test_string_and_non_real_inputs_name_the_input(both_backends, name, value):
    for clo in both_backends.values():
        with pytest.raises(ValueError, match=rf"^{name}: expected real numbers"):
            clo.evaluate(**{**BASE, name: value})


@pytest.mark.parametrize("empty", [{"beta_surface": np.zeros(0)}, {"beta_surface": np.zeros((0, 3))},
                                   {"size_ratio": np.zeros((2, 0)) + 0.2},
                                   {"beta_surface": np.zeros(0), "beta_subsurface": np.zeros(1)}])
def test_empty_in_empty_out_in_both_backends(both_backends, empty):
    shape = np.broadcast_shapes(*(np.shape(v) for v in empty.values()))
    for key, clo in both_backends.items():
        out = clo.evaluate(**{**BASE, **empty})
        assert set(out) == set(OUTPUT_NAMES)
        for name in OUTPUT_NAMES:
            assert out[name].shape == shape and out[name].dtype == np.float64, (key, name)


@pytest.mark.parametrize("n, chunk_rows", [(50, 1000), (50, 7)])
def test_evaluate_into_given_arrays_equals_fresh_result(both_backends, n, chunk_rows):
    x = random_inputs(n, seed=3)
    for clo in both_backends.values():
        clo.chunk_rows = chunk_rows
        try:
            fresh = clo.evaluate(**x, out_of_range="clip")  # (the Cui fit's sigma range is narrower)
            out = {name: np.full(n, -1.0) for name in OUTPUT_NAMES}
            result = clo.evaluate(**x, out_of_range="clip", out=out)
        finally:
            del clo.chunk_rows  # back to the class default
        for name in OUTPUT_NAMES:
            assert result[name] is out[name]
            np.testing.assert_array_equal(out[name], fresh[name])
    with pytest.raises(ValueError, match="out\\['zeta_surface'\\] must be"):
        CuiClosure().evaluate(**x, out_of_range="clip", out={name: np.empty(n - 1) for name in OUTPUT_NAMES})


def test_surface_acceptance_exponent_from_the_model_files(tmp_path):
    """kappa of the split's surface acceptance travels with the closure: ONNX metadata, Cui JSON;
    absent means the hard cap (inf); a bad value is refused with the key named."""
    plain = OnnxClosure(build_contract_model(tmp_path / "plain.onnx"))
    assert plain.surface_acceptance_exponent == np.inf
    kappa = OnnxClosure(build_contract_model(tmp_path / "k.onnx",
                                             extra_metadata={"bedsorting.surface_acceptance_exponent": "4.25"}))
    assert kappa.surface_acceptance_exponent == 4.25
    with pytest.raises(ValueError, match="surface_acceptance_exponent"):
        OnnxClosure(build_contract_model(tmp_path / "bad.onnx",
                                         extra_metadata={"bedsorting.surface_acceptance_exponent": "0.5"}))
    params = json.loads(Path(CuiClosure().source).read_text())
    assert CuiClosure(params).surface_acceptance_exponent == params.get("surface_acceptance_exponent", np.inf)
    assert CuiClosure({**params, "surface_acceptance_exponent": 3.0}).surface_acceptance_exponent == 3.0
    with pytest.raises(ValueError, match="surface_acceptance_exponent"):
        CuiClosure({**params, "surface_acceptance_exponent": float("nan")})


@pytest.mark.parametrize("chunk_rows", [32768, 7])
def test_no_entry_edges_close_the_surface_above_the_data_in_both_evaluation_paths(chunk_rows):
    """A closure with ``entry_edge``/``no_entry_edge`` keeps its own values at and below the entry
    edge, passes nothing through the surface (zeta*_a = inf) at and above the no-entry edge,
    zeta*_a / g between; the subsurface and beta_sat are untouched; the two keys come together."""
    p = copy.deepcopy(CuiClosure().parameters)
    for key in ("entry_edge", "no_entry_edge"):
        p.pop(key, None)
    plain = CuiClosure(copy.deepcopy(p))
    assert plain.no_entry_edge == 0.0
    clo = CuiClosure(dict(p, entry_edge=0.35, no_entry_edge=0.4))
    clo.chunk_rows = chunk_rows
    s = np.array([0.2, 0.3, 0.35, 0.36, 0.375, 0.39, 0.4, 0.45] * 3)
    x = dict(size_ratio=s, gravel_porosity=0.41, fine_porosity=0.4, out_of_range="clip")
    got, own = clo.evaluate(**x), plain.evaluate(**x)
    g = physics.surface_passage_weight(s, 0.35, 0.4)
    inside = (g > 0) & (g < 1)
    assert inside.sum() == 9
    np.testing.assert_allclose(got["zeta_surface"][g > 0], own["zeta_surface"][g > 0] / g[g > 0], rtol=1e-14)
    np.testing.assert_array_equal(got["zeta_surface"][s <= 0.35], own["zeta_surface"][s <= 0.35])
    assert np.all(np.isinf(got["zeta_surface"][s >= 0.4]))
    for k in ("zeta_subsurface", "beta_sat_surface", "beta_sat_subsurface"):
        np.testing.assert_array_equal(got[k], own[k])
    with pytest.raises(ValueError, match="come together"):
        CuiClosure(dict(p, entry_edge=0.35))
    with pytest.raises(ValueError, match="entry_edge 0.4 and no_entry_edge 0.35"):
        CuiClosure(dict(p, entry_edge=0.4, no_entry_edge=0.35))


@pytest.mark.parametrize("chunk_rows", [32768, 7])
def test_free_sifting_edge_blends_below_the_data_in_both_evaluation_paths(chunk_rows):
    """A closure with ``free_sifting_edge`` returns its own values at and above the edge, free
    sifting (zeta* = 0, beta_sat = Eq. 3 at f_n = 1) at and below d85/D15 = 0.1, the blend of
    physics.toward_free_sifting between; on the direct and on the chunked path alike."""
    p = copy.deepcopy(CuiClosure().parameters)
    p.pop("free_sifting_edge", None)                # the shipped parameters have one
    plain = CuiClosure(copy.deepcopy(p))
    assert plain.free_sifting_edge == 0.0
    p["free_sifting_edge"] = 0.15
    clo = CuiClosure(p)
    clo.chunk_rows = chunk_rows
    s = np.array([0.05, 0.08, 0.1, 0.12, 0.15, 0.2, 0.3] * 3)
    x = dict(size_ratio=s, gravel_porosity=0.41, fine_porosity=0.4, out_of_range="clip")
    got, own = clo.evaluate(**x), plain.evaluate(**x)
    full = physics.saturation_fine_fraction(0.41, 0.4)
    w = physics.free_sifting_weight(s, 0.15)
    for k in ("zeta_surface", "zeta_subsurface"):
        np.testing.assert_allclose(got[k], w * own[k], rtol=1e-14)
    for k in ("beta_sat_surface", "beta_sat_subsurface"):
        np.testing.assert_allclose(got[k], w * own[k] + (1 - w) * full, rtol=1e-14)
    assert np.all(got["zeta_surface"][s <= 0.1] == 0.0) and np.all(got["zeta_surface"][s >= 0.15] > 0)
    with pytest.raises(ValueError, match="free_sifting_edge"):
        CuiClosure(dict(p, free_sifting_edge=0.0))


def test_free_sifting_ratio_moves_the_free_sifting_point_below_the_paper_s():
    """A file's ``free_sifting_ratio`` r replaces the paper's 0.1: with edge 0.1 and r 0.05 the
    weight at d/D 0.07 is ln(0.07 / 0.05) / ln(0.1 / 0.05) = 0.48543 (by hand), the closure's own
    values at 0.1, free sifting at and below 0.05; refused outside (0, 1]."""
    p = copy.deepcopy(CuiClosure().parameters)
    for key in ("free_sifting_edge", "free_sifting_ratio"):
        p.pop(key, None)
    plain = CuiClosure(copy.deepcopy(p))
    assert plain.free_sifting_ratio == physics.FREE_SIFTING_THROAT_RATIO == 0.1
    clo = CuiClosure(dict(p, free_sifting_edge=0.1, free_sifting_ratio=0.05))
    assert clo.free_sifting_ratio == 0.05
    s = np.array([0.04, 0.05, 0.07, 0.1, 0.2])
    x = dict(size_ratio=s, gravel_porosity=0.41, fine_porosity=0.4, out_of_range="clip")
    got, own = clo.evaluate(**x), plain.evaluate(**x)
    w = np.array([0.0, 0.0, 0.485426827170242, 1.0, 1.0])
    full = (1 - 0.4) * 0.41 / (1 - 0.4 * 0.41)               # Eq. 3 at f_n = 1
    np.testing.assert_allclose(got["zeta_surface"], w * own["zeta_surface"], rtol=1e-12)
    np.testing.assert_allclose(got["beta_sat_subsurface"], w * own["beta_sat_subsurface"] + (1 - w) * full,
                               rtol=1e-12)
    for bad in (0.0, 1.5, "x"):
        with pytest.raises(ValueError, match="free_sifting_ratio"):
            CuiClosure(dict(p, free_sifting_edge=0.1, free_sifting_ratio=bad))
