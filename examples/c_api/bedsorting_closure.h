/*
 * bedsorting_closure.h -- a small C interface to a bedsorting ONNX closure, for C, C++ and
 * Fortran codes (Fortran through iso_c_binding: examples/fortran_api/bedsorting_closure.f90).
 *
 * It wraps the onnxruntime C API (one session per handle) and keeps the contract of
 * docs/design.md section 2: seven float32 inputs, four float32 outputs, and the same range check
 * as the Python closure (load_closure().evaluate): an input outside the model's
 * "bedsorting.valid_ranges", or NaN, is refused with a message naming the input, the node, the
 * value and the range; nothing is clipped.
 *
 * Arrays live in the caller's memory and are not copied: `inputs` holds n values of each input
 * in the order of bsc_input_names, one input after the other (inputs[i * n + k] is input i at
 * node k), `outputs` the same for the four outputs.  In Fortran that is simply
 *   real(c_float) :: inputs(n, 7), outputs(n, 4)
 * zeta_surface and zeta_subsurface are +inf where the layer is saturated (it traps nothing more).
 *
 * The outputs are the ONNX graph's.  Three rules of the Python closure are the caller's, from the
 * metadata (bsc_metadata): "bedsorting.surface_acceptance_exponent" (kappa of the two-layer
 * split); "bedsorting.entry_edge" with "bedsorting.no_entry_edge" (e1 < e2): above e1 scale the
 * surface's passage with g = ln(e2 / t) / ln(e2 / e1) clipped to [0, 1], zeta_surface ->
 * zeta_surface / g (+inf where g = 0: no fine passes the surface), t the throat ratio d85/D15 =
 * size_ratio (sigma_f sigma_g)^1.0364; and "bedsorting.free_sifting_edge": below that throat
 * ratio blend toward free sifting with w = ln(t / r) / ln(edge / r) clipped to [0, 1], r the
 * free-sifting ratio "bedsorting.free_sifting_ratio" (absent: 0.1):
 * zeta -> w zeta (0 where w = 0), beta_sat -> w beta_sat + (1 - w) (1 - p_f) p_g / (1 - p_f p_g)
 * (docs/design.md section 2).
 *
 * Every call but bsc_close returns 0 on success; otherwise bsc_message(closure) says why.
 * A handle serves one thread at a time (its message buffer is shared).
 */
#ifndef BEDSORTING_CLOSURE_H
#define BEDSORTING_CLOSURE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define BSC_N_INPUTS 7
#define BSC_N_OUTPUTS 4

extern const char *const bsc_input_names[BSC_N_INPUTS];
extern const char *const bsc_output_names[BSC_N_OUTPUTS];

typedef struct bsc_closure bsc_closure;

/* Open MODEL.onnx (threads: onnxruntime intra-op threads, 0 = its default).  Like sqlite3_open,
 * *closure is set even on failure (to hold the message; NULL only when out of memory): call
 * bsc_close on it either way.  Fails on a file that does not follow the contract (major
 * version 1, the seven inputs, valid ranges in the metadata). */
int bsc_open(const char *model_path, int threads, bsc_closure **closure);

/* Evaluate n nodes (n >= 0): inputs [7][n] -> outputs [4][n]. */
int bsc_evaluate(bsc_closure *closure, int64_t n, const float *inputs, float *outputs);

/* The valid range [lo, hi] of input `input` (0-based index into bsc_input_names). */
int bsc_valid_range(bsc_closure *closure, int input, double *lo, double *hi);

/* Copy the model's metadata value for `key` into value[size] (NUL-terminated, truncated like
 * snprintf); returns the value's full length, or -1 when the key is absent. */
int64_t bsc_metadata(bsc_closure *closure, const char *key, char *value, size_t size);

/* The last error message ("" if none). */
const char *bsc_message(const bsc_closure *closure);

void bsc_close(bsc_closure *closure);

#ifdef __cplusplus
}
#endif
#endif
