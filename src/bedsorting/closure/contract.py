"""The closure contract (docs/design.md section 2): names, units, physical bounds, validation.

Every backend (:class:`~bedsorting.closure.cui.CuiClosure`,
:class:`~bedsorting.closure.onnx_backend.OnnxClosure`) takes the same seven inputs and
returns the same four outputs.  The ONNX form of the contract, for callers in C, C++ or
Fortran through the onnxruntime C API:

* inputs: seven float32 tensors of shape ``[batch]`` named as :data:`INPUT_NAMES`;
* outputs: four float32 tensors of shape ``[batch]`` named as :data:`OUTPUT_NAMES`;
* ``metadata_props``: ``bedsorting.contract_version`` (must equal
  :data:`CONTRACT_VERSION`), ``bedsorting.valid_ranges`` (JSON object name -> [lo, hi]),
  and, for a trained model, ``bedsorting.inputs`` (names, units, ranges),
  ``bedsorting.outputs``, ``bedsorting.training_data_sha256``,
  ``bedsorting.dem_config_hash``, ``bedsorting.package_version``,
  ``bedsorting.test_metrics``.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Mapping, Protocol, runtime_checkable

import numpy as np

from bedsorting.closure import physics

CONTRACT_VERSION = "1.0"
METADATA_PREFIX = "bedsorting."


@dataclass(frozen=True)
class Quantity:
    name: str
    meaning: str
    units: str


INPUTS = (
    Quantity("size_ratio", "characteristic fine over gravel diameter d/D", "-"),
    Quantity("gravel_porosity", "porosity p_g of the clean gravel framework", "-"),
    Quantity("fine_porosity", "porosity p_f of a deposit of fines", "-"),
    Quantity("gravel_gsd_sigma", "geometric standard deviation of gravel sizes", "-"),
    Quantity("fine_gsd_sigma", "geometric standard deviation of fine sizes", "-"),
    Quantity("beta_surface", "fine fraction of the surface layer", "-"),
    Quantity("beta_subsurface", "fine fraction of the subsurface layer", "-"),
)
OUTPUTS = (
    Quantity("zeta_surface", "trapping coefficient of the surface layer times D (zeta* = zeta D)", "-"),
    Quantity("zeta_subsurface", "trapping coefficient of the subsurface layer times D", "-"),
    Quantity("beta_sat_surface", "saturation fine fraction of the surface layer", "-"),
    Quantity("beta_sat_subsurface", "saturation fine fraction of the subsurface layer", "-"),
)
INPUT_NAMES = tuple(q.name for q in INPUTS)
OUTPUT_NAMES = tuple(q.name for q in OUTPUTS)

# Bounds every input must satisfy whatever the backend (physics, not fit): (lo, hi, text).
# These are never clipped: a value outside them is an error in the caller's data.
PHYSICAL_BOUNDS = {
    "size_ratio": (0.0, np.inf, "(0, inf)", lambda a: a > 0.0),
    "gravel_porosity": (0.0, 1.0, "[0, 1)", lambda a: (a >= 0.0) & (a < 1.0)),
    "fine_porosity": (0.0, 1.0, "[0, 1)", lambda a: (a >= 0.0) & (a < 1.0)),
    "gravel_gsd_sigma": (1.0, np.inf, "[1, inf)", lambda a: a >= 1.0),
    "fine_gsd_sigma": (1.0, np.inf, "[1, inf)", lambda a: a >= 1.0),
    "beta_surface": (0.0, 1.0, "[0, 1)", lambda a: (a >= 0.0) & (a < 1.0)),
    "beta_subsurface": (0.0, 1.0, "[0, 1)", lambda a: (a >= 0.0) & (a < 1.0)),
}


def _describe_bad(name: str, values: np.ndarray, bad: np.ndarray, valid: str) -> str:
    flat_bad = np.flatnonzero(bad.ravel())
    first = int(flat_bad[0])
    example = float(values.ravel()[first])
    return (f"{name}: {flat_bad.size} of {values.size} entries outside the valid range {valid} "
            f"(NaN counts as outside), e.g. {example!r} at flat index {first}")


def as_float_array(name: str, value) -> np.ndarray:
    """``value`` as a float64 array (no copy when it already is one), or a ``ValueError``
    naming the input when it is not real numbers (strings, bytes, complex, objects)."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name}: expected real numbers, got the string {value!r}")
    array = np.asarray(value)
    kind = array.dtype.kind
    if kind in "fiub":
        return array.astype(np.float64, copy=False)
    if kind == "O":
        if any(isinstance(x, (str, bytes)) for x in array.flat):
            raise ValueError(f"{name}: expected real numbers, got strings among the values")
        try:
            return array.astype(np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: expected real numbers: {exc}") from None
    raise ValueError(f"{name}: expected real numbers, got values of dtype {array.dtype}")


def _number(name: str, value, where: str, valid: str) -> float:
    """``float(value)`` of the closure constant ``name``, or a ValueError naming it and ``valid``."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {name} {value!r} is not a number; valid: {valid}") from None


def check_acceptance_exponent(value, where: str) -> float:
    """``kappa`` of a closure file: a number >= 1 (``inf`` allowed: the hard cap)."""
    kappa = _number("surface_acceptance_exponent", value, where, ">= 1")
    if not kappa >= 1.0:                      # NaN fails too
        raise ValueError(f"{where}: surface_acceptance_exponent {kappa!r} is invalid; valid: >= 1 (inf: hard cap)")
    return kappa


def check_free_sifting_edge(value, where: str) -> float:
    """The smallest throat ratio of a closure's data (``free_sifting_edge``): a number in (0, 1]."""
    edge = _number("free_sifting_edge", value, where, "(0, 1]")
    if not 0.0 < edge <= 1.0:
        raise ValueError(f"{where}: free_sifting_edge {edge!r} is invalid; valid: (0, 1] (a throat ratio d85/D15)")
    return edge


def check_free_sifting_ratio(value, where: str) -> float:
    """The throat ratio at which a closure reaches free sifting (``free_sifting_ratio``): a number
    in (0, 1]."""
    ratio = _number("free_sifting_ratio", value, where, "(0, 1]")
    if not 0.0 < ratio <= 1.0:
        raise ValueError(f"{where}: free_sifting_ratio {ratio!r} is invalid; valid: (0, 1] (a throat ratio d85/D15)")
    return ratio


def check_entry_edges(entry, no_entry, where: str) -> tuple[float, float]:
    """``entry_edge`` and ``no_entry_edge`` of a closure file: throat ratios with
    ``0 < entry_edge < no_entry_edge <= 1``."""
    e1, e2 = (_number(name, value, where, "(0, 1]") for name, value in (("entry_edge", entry),
                                                                      ("no_entry_edge", no_entry)))
    if not 0.0 < e1 < e2 <= 1.0:
        raise ValueError(f"{where}: entry_edge {e1!r} and no_entry_edge {e2!r} are invalid; valid: "
                         f"0 < entry_edge < no_entry_edge <= 1 (throat ratios d85/D15)")
    return e1, e2


#: The closure constants a model file may carry beside its graph or coefficients (ONNX metadata
#: ``bedsorting.<key>``, Cui JSON keys), read by :meth:`BaseClosure._read_constants`.
CONSTANT_KEYS = ("surface_acceptance_exponent", "free_sifting_edge", "free_sifting_ratio", "entry_edge",
                 "no_entry_edge")


def check_inputs(inputs: Mapping[str, object], valid_ranges: Mapping[str, tuple[float, float]],
                 out_of_range: str = "raise") -> dict[str, np.ndarray]:
    """Validate closure inputs (and check that they broadcast together).

    Parameters
    ----------
    inputs : mapping
        The seven inputs of :data:`INPUT_NAMES` (array_like, broadcastable).
    valid_ranges : mapping
        The backend's fitted ranges, name -> (lo, hi), inclusive.
    out_of_range : {"raise", "clip"}
        What to do with values inside the physical bounds but outside ``valid_ranges``.

    Returns
    -------
    dict
        Name -> float64 array of the input's own shape (the caller's array itself where it
        was float64 and needed no clipping: no copies on the hot path).

    Raises
    ------
    ValueError
        Naming the input, the valid range and the number of offending entries.
    """
    if out_of_range not in ("raise", "clip"):
        raise ValueError(f"out_of_range must be 'raise' or 'clip', got {out_of_range!r}")
    missing = [n for n in INPUT_NAMES if n not in inputs]
    if missing:
        raise ValueError(f"missing closure inputs: {', '.join(missing)} (need {', '.join(INPUT_NAMES)})")
    unknown = [n for n in inputs if n not in INPUT_NAMES]
    if unknown:
        raise ValueError(f"unknown closure inputs: {', '.join(unknown)} (valid: {', '.join(INPUT_NAMES)})")
    arrays = [as_float_array(n, inputs[n]) for n in INPUT_NAMES]
    try:
        np.broadcast_shapes(*(a.shape for a in arrays))
    except ValueError:
        shapes = ", ".join(f"{n}{a.shape}" for n, a in zip(INPUT_NAMES, arrays))
        raise ValueError(f"closure inputs do not broadcast together: {shapes}") from None
    out = {}
    for name, values in zip(INPUT_NAMES, arrays):
        # fast path: two reductions per input (NaN propagates through min/max and fails
        # every comparison); the element-wise masks are built only to report an error
        lo_phys, hi_phys, text, ok = PHYSICAL_BOUNDS[name]
        lo, hi = valid_ranges[name]
        if values.size:
            vmin, vmax = float(values.min()), float(values.max())
        else:
            vmin, vmax = lo, hi
        if not (vmin >= lo_phys and vmax <= hi_phys and ok(np.array([vmin, vmax])).all()):
            bad = ~ok(values)
            raise ValueError(_describe_bad(name, values, bad, text))
        if vmin < lo or vmax > hi:
            if out_of_range == "raise":
                outside = (values < lo) | (values > hi)
                raise ValueError(
                    _describe_bad(name, values, outside, f"[{lo:g}, {hi:g}] of this closure")
                    + "; pass out_of_range='clip' to clip to the range instead")
            values = np.clip(values, lo, hi)
        out[name] = values
    return out


# What every output must satisfy (the contract, whatever the backend): (test on min and max,
# element-wise test, text).  zeta* may be +inf (a saturated layer traps at an infinite rate).
OUTPUT_BOUNDS = {
    "zeta_surface": (lambda lo, hi: lo >= 0.0, lambda a: a >= 0.0, "[0, inf]"),
    "zeta_subsurface": (lambda lo, hi: lo >= 0.0, lambda a: a >= 0.0, "[0, inf]"),
    "beta_sat_surface": (lambda lo, hi: lo >= 0.0 and hi < 1.0, lambda a: (a >= 0.0) & (a < 1.0), "[0, 1)"),
    "beta_sat_subsurface": (lambda lo, hi: lo >= 0.0 and hi < 1.0, lambda a: (a >= 0.0) & (a < 1.0), "[0, 1)"),
}


class ClosureOutputError(ValueError):
    """A closure returned an output outside the contract (NaN, negative, beta_sat >= 1);
    ``index`` is the flat index of the first offending entry."""

    def __init__(self, message: str, index: int):
        super().__init__(message)
        self.index = index


def check_outputs(outputs: Mapping[str, np.ndarray], where: str = "closure") -> None:
    """Check the four outputs against :data:`OUTPUT_BOUNDS` (a min/max pass each).

    Raises
    ------
    ClosureOutputError
        Naming the output, the count and an example of the offending entries (NaN counts as
        outside).
    """
    for name, (fast, ok, text) in OUTPUT_BOUNDS.items():
        values = np.asarray(outputs[name])
        if values.size == 0:
            continue
        if not fast(float(values.min()), float(values.max())):  # NaN fails every comparison
            bad = ~ok(values)
            message = _describe_bad(name, values, bad, text).replace("valid range", "range the contract allows")
            raise ClosureOutputError(f"{where} returned an inadmissible output: {message}",
                                     int(np.flatnonzero(bad.ravel())[0]))


def check_valid_ranges(ranges: Mapping[str, object], where: str) -> dict[str, tuple[float, float]]:
    """A closure's fitted ranges as ``{name: (lo, hi)}`` floats, checked: every input has one,
    ``lo <= hi``, no NaN (NaN would disable the range check silently), and the range meets
    the input's physical bounds."""
    out = {}
    for name in INPUT_NAMES:
        if name not in ranges:
            raise ValueError(f"{where}: valid_ranges lacks {name}")
        try:
            lo, hi = (float(x) for x in ranges[name])
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: valid_ranges.{name} must be [lo, hi] numbers, got "
                             f"{ranges[name]!r} ({exc})") from None
        if np.isnan(lo) or np.isnan(hi):
            raise ValueError(f"{where}: valid_ranges.{name} = [{lo}, {hi}] contains NaN")
        if not lo <= hi:
            raise ValueError(f"{where}: valid_ranges.{name} = [{lo}, {hi}] is empty (lo > hi)")
        lo_phys, hi_phys, text, _ = PHYSICAL_BOUNDS[name]
        if hi < lo_phys or lo > hi_phys:
            raise ValueError(f"{where}: valid_ranges.{name} = [{lo}, {hi}] lies outside the physical "
                             f"range {text}")
        out[name] = (lo, hi)
    return out


def probe_inputs(valid_ranges: Mapping[str, tuple[float, float]], points: int = 3) -> dict[str, np.ndarray]:
    """A full factorial grid of ``points`` values per input spanning ``valid_ranges`` (clipped
    into the physical bounds; an infinite end is replaced by a finite neighbour): the inputs
    on which a closure is probed once on load."""
    axes = []
    for name in INPUT_NAMES:
        lo, hi = valid_ranges[name]
        lo_phys, hi_phys, _, ok = PHYSICAL_BOUNDS[name]
        lo = max(lo, lo_phys)
        hi = min(hi, hi_phys)
        if not np.isfinite(hi):
            hi = lo + 1.0
        values = np.linspace(lo, hi, points)
        inside = ok(values)
        # open physical ends (size_ratio > 0, beta < 1, porosity < 1): step just inside
        values = np.where(inside, values, np.where(values <= lo_phys, np.nextafter(lo_phys, np.inf),
                                                   np.nextafter(hi_phys, -np.inf)))
        axes.append(values)
    mesh = np.meshgrid(*axes, indexing="ij")
    return {name: m.ravel() for name, m in zip(INPUT_NAMES, mesh)}


_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool(threads: int) -> ThreadPoolExecutor:
    """A thread pool of ``threads`` workers, kept for the process (no thread start-up at
    every evaluation)."""
    if threads not in _POOLS:
        _POOLS[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="bedsorting-closure")
    return _POOLS[threads]


@runtime_checkable
class Closure(Protocol):
    """What the landlab component and other morphodynamic codes call.

    ``evaluate`` takes the seven inputs of :data:`INPUT_NAMES` as keyword arguments
    (array_like, broadcast together) and returns a dict of the four
    :data:`OUTPUT_NAMES` as float64 arrays of the broadcast shape.
    """

    valid_ranges: Mapping[str, tuple[float, float]]

    def evaluate(self, *, size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma,
                 fine_gsd_sigma, beta_surface, beta_subsurface,
                 out_of_range: str = "raise") -> dict[str, np.ndarray]: ...


class BaseClosure:
    """Validation, broadcasting and chunked, threaded evaluation shared by the backends.

    Subclasses implement ``_evaluate(inputs) -> dict`` on validated float64 arrays that
    broadcast together (0-d or 1-D of one length), returning the four outputs at the
    broadcast shape.  Batches larger than :attr:`chunk_rows` are cut into chunks evaluated
    on :attr:`threads` threads (numpy releases the GIL in its loops; chunks small enough
    for the cache also avoid page faults of huge temporaries).  Results do not depend on
    the chunking: every output is element-wise.
    """

    valid_ranges: Mapping[str, tuple[float, float]]
    #: ``kappa`` of the surface acceptance ``1 - x_a^kappa`` in the two-layer split
    #: (:func:`~bedsorting.closure.physics.surface_acceptance`); ``inf``: the hard cap
    surface_acceptance_exponent: float = float("inf")
    #: the smallest throat ratio d85/D15 of the closure's data: below it the outputs go toward
    #: free sifting, reached at :attr:`free_sifting_ratio` (:meth:`_beyond_the_data`); 0: off
    #: (the closure's own values everywhere)
    free_sifting_edge: float = 0.0
    #: the throat ratio at and below which the fines sift freely (file key ``free_sifting_ratio``;
    #: absent: :data:`~bedsorting.closure.physics.FREE_SIFTING_THROAT_RATIO`, the paper's 0.1)
    free_sifting_ratio: float = physics.FREE_SIFTING_THROAT_RATIO
    #: the largest throat ratio at which the closure's data put fines below the surface, and the
    #: smallest above it where none entered: between them the surface's passage falls to 0
    #: (:meth:`_beyond_the_data`, :func:`~bedsorting.closure.physics.toward_no_entry`);
    #: no_entry_edge 0: off
    entry_edge: float = 0.0
    no_entry_edge: float = 0.0
    chunk_rows: int = 32768
    threads: int | None = None          # None: os.cpu_count()
    _threaded_chunks = True

    def evaluate(self, *, size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma=1.0,
                 fine_gsd_sigma=1.0, beta_surface=0.0, beta_subsurface=0.0,
                 out_of_range: str = "raise", out: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Evaluate the closure (docs/design.md section 2).

        Parameters
        ----------
        size_ratio : array_like
            d/D (-).
        gravel_porosity, fine_porosity : array_like
            ``p_g`` and ``p_f`` (-).
        gravel_gsd_sigma, fine_gsd_sigma : array_like, optional
            Geometric standard deviations of the size distributions (-), 1 = uniform.
        beta_surface, beta_subsurface : array_like, optional
            Fine fractions of the two layers (-).
        out_of_range : {"raise", "clip"}
            Inputs outside :attr:`valid_ranges` raise ``ValueError`` unless "clip".
        out : dict, optional
            Output name -> C-contiguous float64 array of the broadcast shape to write into
            (a caller that evaluates every step reuses them: no fresh arrays to page-fault
            in); returned as the result.  On an error their content is undefined.

        Returns
        -------
        dict
            ``zeta_surface``, ``zeta_subsurface`` (zeta* = zeta D, -), ``beta_sat_surface``,
            ``beta_sat_subsurface`` (-), float64 arrays of the broadcast shape (fresh, or
            ``out``).
        """
        inputs = check_inputs(
            dict(size_ratio=size_ratio, gravel_porosity=gravel_porosity, fine_porosity=fine_porosity,
                 gravel_gsd_sigma=gravel_gsd_sigma, fine_gsd_sigma=fine_gsd_sigma,
                 beta_surface=beta_surface, beta_subsurface=beta_subsurface),
            self.valid_ranges, out_of_range)
        shape = np.broadcast_shapes(*(a.shape for a in inputs.values()))
        n = int(np.prod(shape))
        if out is not None:
            for k in OUTPUT_NAMES:
                given = out[k]
                if not (isinstance(given, np.ndarray) and given.shape == shape and given.dtype == np.float64
                        and given.flags.c_contiguous and given.flags.writeable):
                    raise ValueError(f"out[{k!r}] must be a writable C-contiguous float64 array of shape {shape}")
        if n == 0:  # empty in, empty out (of the broadcast shape), whatever the backend
            return {k: np.empty(shape, dtype=np.float64) for k in OUTPUT_NAMES} if out is None else dict(out)
        # flatten: 1-element inputs stay 0-d scalars, the others become 1-D of length n
        flat = {k: (a.reshape(()) if a.size == 1 else np.broadcast_to(a, shape).reshape(-1))
                for k, a in inputs.items()}
        if (not self._threaded_chunks or n <= self.chunk_rows) and out is None:
            res = self._evaluate(flat)
            # always fresh, writable arrays of the broadcast shape
            res = {k: (np.full(n, v, dtype=np.float64) if np.ndim(v) == 0 else
                       np.array(np.broadcast_to(v, (n,)), dtype=np.float64) if np.shape(v) != (n,) else v)
                   for k, v in res.items()}
            res = {k: v.reshape(shape) for k, v in self._beyond_the_data(res, flat).items()}
            check_outputs(res, self._output_where())
            return res
        result = out
        out = ({k: np.empty(n, dtype=np.float64) for k in OUTPUT_NAMES} if result is None else
               {k: v.reshape(-1) for k, v in result.items()})

        def work(start: int) -> None:
            stop = min(start + self.chunk_rows, n)
            res = self._evaluate({k: (a if a.ndim == 0 else a[start:stop]) for k, a in flat.items()})
            for k in OUTPUT_NAMES:
                out[k][start:stop] = res[k]
            self._beyond_the_data({k: out[k][start:stop] for k in OUTPUT_NAMES},
                                      {k: (a if a.ndim == 0 else a[start:stop]) for k, a in flat.items()})
            try:
                check_outputs({k: out[k][start:stop] for k in OUTPUT_NAMES}, self._output_where())
            except ClosureOutputError as exc:
                raise ClosureOutputError(f"{exc} (of rows {start}..{stop - 1}: flat index {start + exc.index})",
                                         start + exc.index) from None

        starts = range(0, n, self.chunk_rows)
        threads = min(self.threads or os.cpu_count() or 1, len(starts))
        if threads > 1:
            list(_pool(threads).map(work, starts))
        else:
            for start in starts:
                work(start)
        return {k: v.reshape(shape) for k, v in out.items()} if result is None else dict(result)

    def _read_constants(self, lookup, where: str) -> None:
        """The closure constants its file may carry (``lookup(key)``: the value or None):
        ``surface_acceptance_exponent``, ``free_sifting_edge``, ``free_sifting_ratio``,
        ``entry_edge`` with ``no_entry_edge``, checked; absent keys keep the class defaults (the
        hard cap; no blend; free sifting at the paper's 0.1; no gate)."""
        kappa = lookup("surface_acceptance_exponent")
        if kappa is not None:
            self.surface_acceptance_exponent = check_acceptance_exponent(kappa, where)
        edge = lookup("free_sifting_edge")
        if edge is not None:
            self.free_sifting_edge = check_free_sifting_edge(edge, where)
        ratio = lookup("free_sifting_ratio")
        if ratio is not None:
            self.free_sifting_ratio = check_free_sifting_ratio(ratio, where)
        entry, no_entry = lookup("entry_edge"), lookup("no_entry_edge")
        if (entry is None) != (no_entry is None):
            raise ValueError(f"{where}: entry_edge and no_entry_edge come together; only one is given")
        if entry is not None:
            self.entry_edge, self.no_entry_edge = check_entry_edges(entry, no_entry, where)

    def _beyond_the_data(self, res: dict[str, np.ndarray], inputs: dict[str, np.ndarray]) -> dict:
        """Above :attr:`entry_edge` scale the surface's passage toward none at :attr:`no_entry_edge`
        (:func:`~bedsorting.closure.physics.toward_no_entry`); below :attr:`free_sifting_edge`
        (the smallest throat ratio of the closure's data) blend
        ``res`` (1-D or 0-d flat arrays, written in place) toward free sifting
        (:func:`~bedsorting.closure.physics.free_sifting_weight`, ``toward_free_sifting``):
        the closure's edge values at its data's edge, free sifting at :attr:`free_sifting_ratio`
        (the paper's d85/D15 = 0.1 unless the file gives it; docs/design.md section 2)."""
        if not (self.free_sifting_edge > 0.0 or self.no_entry_edge > 0.0):
            return res
        t = physics.throat_ratio(inputs["size_ratio"], inputs["fine_gsd_sigma"], inputs["gravel_gsd_sigma"])
        if self.no_entry_edge > 0.0:
            g = physics.surface_passage_weight(t, self.entry_edge, self.no_entry_edge)
            if not np.all(g == 1.0):
                physics.toward_no_entry(res, g)
        if self.free_sifting_edge > 0.0:
            w = physics.free_sifting_weight(t, self.free_sifting_edge, self.free_sifting_ratio)
            if not np.all(w == 1.0):
                physics.toward_free_sifting(res, w, inputs["gravel_porosity"], inputs["fine_porosity"])
        return res

    def _evaluate(self, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def _output_where(self) -> str:
        return repr(self)

    def _probe(self, where: str) -> None:
        """Evaluate once on a small grid of valid inputs (:func:`probe_inputs`, 3^7 rows):
        a closure that returns NaN, a negative ``zeta*`` or ``beta_sat`` outside [0, 1) there
        is refused now instead of writing NaN into a model's fields later."""
        grid = probe_inputs(self.valid_ranges)
        try:
            self.evaluate(**grid)
        except ClosureOutputError as exc:
            row = {k: float(v[exc.index]) for k, v in grid.items()}
            raise ValueError(f"{where}: refused: on valid inputs the closure returns inadmissible outputs "
                             f"({exc}); the inputs of that row: {row}") from None
