"""ONNX export of the structured closure network (docs/design.md section 2).

The exported graph holds the whole closure: the log features and their standardisation,
the MLP, the sigmoid/softplus heads and Eqs. 1-4 (:mod:`.torch_physics`), all float32.
Seven float32 ``[batch]`` inputs and four float32 ``[batch]`` outputs carry the contract's
names (:data:`~bedsorting.closure.contract.INPUT_NAMES`,
:data:`~bedsorting.closure.contract.OUTPUT_NAMES`); the batch axis is dynamic; the opset is
pinned (:data:`OPSET`); the weights are stored inside the file (no external data).

Infinity: at ``beta >= beta_sat`` the graph returns ``zeta = +inf`` (IEEE float32), exactly
as :func:`bedsorting.closure.physics.trapping_coefficient`; ``exp(-zeta L)`` is then ``0``
in any language, and the landlab component treats the layer as sealed.

``metadata_props`` (keys prefixed ``bedsorting.``, values strings, JSON where structured):
``contract_version``, ``valid_ranges``, ``inputs``, ``outputs``, ``training_data_sha256``,
``dem_config_hash``, ``package_version``, ``test_metrics`` and ``training`` (what the caller
passes: the pipeline gives optimiser, thread count and preset, and keeps wall times for the
model card, so that the same training gives the same file).

Nothing else: the exporter's own annotations (``pkg.torch.onnx.stack_trace`` with the source
files' absolute paths, ``namespace``, class hierarchies, fx node texts, graph signatures)
and every ``doc_string`` below the model's are removed (:func:`scrub_exporter_metadata`), so
the file says nothing about the machine that built it, and the same weights and metadata
give the same bytes wherever they are exported.
"""
from __future__ import annotations

import copy
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from bedsorting import __version__
from bedsorting.closure.contract import (CONSTANT_KEYS, CONTRACT_VERSION, INPUT_NAMES, INPUTS, METADATA_PREFIX,
                                        OUTPUT_NAMES, OUTPUTS)
from bedsorting.io.files import atomic_write_bytes

__all__ = ["OPSET", "SEALED_ZETA", "export_closure_onnx", "closure_metadata", "compare_with_torch",
           "scrub_exporter_metadata"]

OPSET = 18
#: ``zeta*`` above this counts as sealed when comparing backends: the transmission
#: ``exp(-zeta* n)`` of a layer ``n >= 1`` diameters thick is below ``e^-1000``, 0 in float64.
SEALED_ZETA = 1e3


def _contract_module(net):
    """``net`` wrapped in a module whose arguments carry the contract's names (they name the graph inputs).

    (torch is imported here, not with the module, so that :data:`OPSET` costs no torch import.)
    """
    import torch

    class _ContractModule(torch.nn.Module):
        def __init__(self, net):
            super().__init__()
            self.net = net

        def forward(self, size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma, fine_gsd_sigma,
                    beta_surface, beta_subsurface):
            return self.net(size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma, fine_gsd_sigma,
                            beta_surface, beta_subsurface)

    return _ContractModule(net)


def closure_metadata(valid_ranges: dict, training_data_sha256: str, dem_config_hash: str, test_metrics: dict,
                     training: dict | None = None, constants: Mapping | None = None) -> dict:
    """The ``metadata_props`` of an exported closure (keys without the ``bedsorting.`` prefix).

    ``constants``: the closure constants of :data:`~bedsorting.closure.contract.CONSTANT_KEYS`
    (a fit's info; other keys and None values are left out): ``surface_acceptance_exponent``,
    the ``kappa`` of the surface acceptance ``1 - x_a^kappa`` of the two-layer split
    (docs/design.md section 1; absent: the hard cap); ``free_sifting_edge``, the smallest throat
    ratio d85/D15 of the training data, below which the runtime blends the outputs toward free
    sifting; ``entry_edge`` and ``no_entry_edge``, the throat ratios between which the runtime
    scales the surface's passage to none (docs/design.md section 2; absent: off).
    """
    missing = [n for n in INPUT_NAMES if n not in valid_ranges]
    if missing:
        raise ValueError(f"valid_ranges lacks {', '.join(missing)}")
    ranges = {n: [float(valid_ranges[n][0]), float(valid_ranges[n][1])] for n in INPUT_NAMES}
    return {
        "contract_version": CONTRACT_VERSION,
        "valid_ranges": json.dumps(ranges),
        "inputs": json.dumps([{"name": q.name, "units": q.units, "meaning": q.meaning, "range": ranges[q.name],
                               "dtype": "float32", "shape": ["batch"]} for q in INPUTS]),
        "outputs": json.dumps([{"name": q.name, "units": q.units, "meaning": q.meaning, "dtype": "float32",
                                "shape": ["batch"]} for q in OUTPUTS]),
        "training_data_sha256": str(training_data_sha256),
        "dem_config_hash": str(dem_config_hash),
        "package_version": __version__,
        "test_metrics": json.dumps(test_metrics, default=float),
        "training": json.dumps(training or {}, default=float),
        **{k: repr(float(constants[k])) for k in CONSTANT_KEYS if (constants or {}).get(k) is not None},
    }


def scrub_exporter_metadata(message, _top: bool = True) -> None:
    """Clear ``metadata_props`` and ``doc_string`` of every part of an ONNX proto below ``message``.

    Walks the whole message tree (graph, nodes, attributes and their subgraphs, values,
    initializers, functions); ``message``'s own fields are left for the caller to set.
    """
    fields = message.DESCRIPTOR.fields_by_name
    if not _top:
        if "metadata_props" in fields:
            del message.metadata_props[:]
        if "doc_string" in fields:
            message.doc_string = ""
    for descriptor, value in message.ListFields():
        if descriptor.message_type is None:
            continue
        repeated = getattr(descriptor, "is_repeated", None)  # protobuf >= 5; older: the label
        if repeated is None:
            repeated = descriptor.label == descriptor.LABEL_REPEATED
        if repeated:
            for item in value:
                scrub_exporter_metadata(item, _top=False)
        else:
            scrub_exporter_metadata(value, _top=False)


def export_closure_onnx(model: torch.nn.Module, path, metadata: dict, example_batch: int = 8) -> Path:
    """Export ``model`` (a :class:`~.networks.ClosureNet`) to ``path`` as a contract ONNX file.

    Parameters
    ----------
    model : ClosureNet
        Trained network (any float dtype; a float32 copy is exported).
    path : str or Path
        Destination (written atomically).
    metadata : dict
        From :func:`closure_metadata`; stored as ``metadata_props`` with the ``bedsorting.``
        prefix.
    example_batch : int
        Batch size of the tracing example (the exported batch axis is dynamic).

    Returns
    -------
    Path
        ``path``, after ``onnx.checker.check_model(full_check=True)`` passed.
    """
    import onnx
    import torch

    net32 = copy.deepcopy(model).to(torch.float32).eval()
    wrapper = _contract_module(net32).eval()
    example = tuple(torch.full((example_batch,), v, dtype=torch.float32)
                    for v in (0.2, 0.4, 0.38, 1.2, 1.5, 0.01, 0.005))
    batch = torch.export.Dim("batch", min=1)
    dynamic = {name: {0: batch} for name in INPUT_NAMES}
    with tempfile.TemporaryDirectory() as tmp:
        tmp_file = Path(tmp) / "closure.onnx"
        program = torch.onnx.export(wrapper, example, dynamo=True, input_names=list(INPUT_NAMES),
                                    output_names=list(OUTPUT_NAMES), dynamic_shapes=dynamic,
                                    opset_version=OPSET, external_data=False, optimize=True, verbose=False)
        program.save(os.fspath(tmp_file), external_data=False)
        proto = onnx.load(os.fspath(tmp_file))
    scrub_exporter_metadata(proto)
    del proto.metadata_props[:]
    for key, value in metadata.items():
        entry = proto.metadata_props.add()
        entry.key = METADATA_PREFIX + key
        entry.value = str(value)
    proto.producer_name = "bedsorting"
    proto.producer_version = __version__
    proto.doc_string = ("bedsorting two-layer closure (Eqs. 1-4, docs/design.md section 2): seven float32 [batch] inputs, "
                        "four float32 [batch] outputs; zeta is +inf at saturation.")
    onnx.checker.check_model(proto, full_check=True)
    path = Path(path)
    atomic_write_bytes(path, proto.SerializeToString())
    return path


def compare_with_torch(model: torch.nn.Module, onnx_path, inputs: dict, rtol: float = 1e-5,
                       atol: float = 1e-7, x_compare: float = 0.9) -> dict:
    """Run the float32 torch model and onnxruntime on the same inputs; return the largest deviations.

    ``beta_sat`` must agree elementwise within ``atol + rtol |torch|``.  ``zeta`` must agree so
    on every row whose layer is not close to saturation (``x = beta / beta_sat <= x_compare``);
    closer to saturation ``zeta = zeta_0 exp(phi x / (1 - x))`` is ill-conditioned -- its
    relative sensitivity to ``x`` is ``phi x / (1 - x)^2``, so one float32 ulp of ``beta_sat``
    (computed by a differently fused but equally exact sequence of operations) changes
    ``zeta* = 10`` by 1e-4 and ``zeta* = 1e15`` by a percent; there the largest deviation is
    only reported (``near_saturation_max_rel``), and both backends must agree on which rows
    are *sealed* (``zeta* > SEALED_ZETA`` or ``inf``; ``exp(-zeta* n)`` is 0 either way).

    Returns
    -------
    dict
        ``max_abs``, ``max_rel`` (over the strictly compared entries), ``near_saturation_max_rel``,
        ``inf_rows``, ``compared_rows``, ``rows``, ``ok``.
    """
    import onnxruntime as ort
    import torch

    net32 = copy.deepcopy(model).to(torch.float32).eval()
    feed = {n: np.ascontiguousarray(np.asarray(inputs[n], dtype=np.float32).reshape(-1)) for n in INPUT_NAMES}
    with torch.no_grad():
        ref = dict(zip(OUTPUT_NAMES, (o.numpy().astype(np.float64)
                                      for o in net32(*(torch.from_numpy(feed[n]) for n in INPUT_NAMES)))))
    sess = ort.InferenceSession(os.fspath(onnx_path), providers=["CPUExecutionProvider"])
    got = dict(zip(OUTPUT_NAMES, (np.asarray(g, np.float64) for g in sess.run(list(OUTPUT_NAMES), feed))))
    max_abs = max_rel = near = 0.0
    ok = True
    inf_rows = compared = 0
    for name in OUTPUT_NAMES:
        r, g = ref[name], got[name]
        if name.startswith("zeta_"):
            layer = name[len("zeta_"):]
            sealed_r, sealed_g = ~(np.abs(r) <= SEALED_ZETA), ~(np.abs(g) <= SEALED_ZETA)
            inf_rows += int(sealed_r.sum())
            ok = ok and bool(np.array_equal(sealed_r, sealed_g))
            with np.errstate(divide="ignore", invalid="ignore"):
                x = feed[f"beta_{layer}"].astype(np.float64) / ref[f"beta_sat_{layer}"]
            strict = (x <= x_compare) & ~sealed_r & ~sealed_g
            loose = ~strict & ~sealed_r & ~sealed_g
            if loose.any():
                near = max(near, float((np.abs(g[loose] - r[loose]) / np.abs(r[loose])).max()))
        else:
            strict = np.ones(r.shape, dtype=bool)
        compared += int(strict.sum())
        diff = np.abs(g[strict] - r[strict])
        if diff.size:
            max_abs = max(max_abs, float(diff.max()))
            max_rel = max(max_rel, float((diff / np.maximum(np.abs(r[strict]), 1e-30)).max()))
            ok = ok and bool(np.all(diff <= atol + rtol * np.abs(r[strict])))
    return {"max_abs": max_abs, "max_rel": max_rel, "near_saturation_max_rel": near, "inf_rows": inf_rows,
            "compared_entries": compared, "rows": int(feed["size_ratio"].size), "x_compare": x_compare, "ok": ok}
