/* timotion: two-person text-to-motion diffusion (TIMotion, InterGen) on the CPU. The C API.
 *
 * Usage:
 *   tm_options o = tm_options_default();
 *   tm_context* ctx = NULL;
 *   char err[256];
 *   if (tm_open_file("model.safetensors", &o, &ctx, err, sizeof err) != TM_OK) { puts(err); ... }
 *   size_t n = tm_motion_floats(ctx, 1, 40);              // 1 * 40 * 2 * 262
 *   float* motion = malloc(n * sizeof(float));
 *   const char* text = "two people shake hands";
 *   if (tm_generate(ctx, &text, 1, 40, 0, motion, n, NULL, NULL) != TM_OK)
 *     puts(tm_last_error(ctx));
 *   tm_close(ctx);
 *
 * Rules:
 *   - No global state. A context is independent of every other: one context per thread is
 *     safe (use a context from one thread at a time). Each call sets OpenMP's thread count of
 *     the calling thread to tm_options.threads for its duration and restores it afterwards.
 *   - Nothing passed in crashes the library: NULL pointers, bad sizes and bad files give an
 *     error code, and every C++ exception is caught at this boundary.
 *   - A context compiles its sampler for the last (batch, steps, guidance on/off) it was
 *     called with and a frame count, and reuses it while those stay the same and the frames
 *     requested are at most the compiled count (a shorter motion runs on the same program and
 *     gives the bytes a fresh compile would): repeated calls do not recompile and the
 *     sampling loop allocates nothing.
 *   - The same model, seed, options and thread count give the same bytes on every call.
 *   - Strings are UTF-8 and NUL-terminated. Output buffers are owned by the caller.
 */
#ifndef TIMOTION_H
#define TIMOTION_H

#include <stddef.h>
#include <stdint.h>

#if defined(TIMOTION_BUILDING_LIBRARY)
#define TM_API __attribute__((visibility("default")))
#else
#define TM_API
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* Every function that can fail returns one of these. */
typedef enum tm_status {
  TM_OK = 0,
  TM_ERR_INVALID_ARGUMENT = 1, /* NULL pointer, bad count or size, out-of-range option */
  TM_ERR_IO = 2,               /* the model file cannot be opened or read */
  TM_ERR_FORMAT = 3,           /* the bytes are not a valid timotion model file */
  TM_ERR_CANCELLED = 4,        /* the progress callback returned nonzero */
  TM_ERR_OUT_OF_MEMORY = 5,
  TM_ERR_INTERNAL = 6 /* a bug: please report the message */
} tm_status;

typedef enum tm_precision {
  TM_PRECISION_FP32 = 0, /* float32 everywhere (matches the official PyTorch code to 1e-4) */
  TM_PRECISION_BF16 = 1  /* bfloat16 matrix-product weights (AVX512-BF16 where available) */
} tm_precision;

typedef struct tm_options {
  int threads;    /* OpenMP threads per call; 0: OpenMP's default (all cores) */
  int precision;  /* a tm_precision; fixed when the context is opened (an int, so any
                   * value a caller stores is checked, not undefined behaviour) */
  int max_frames; /* frames per motion accepted by tm_generate, 1 to 1000 */
  int steps;      /* DDIM steps (the official "ddimK" schedule) */
  float cfg;      /* classifier-free guidance weight; < 0: the model's default (3.5) */
  float eta;      /* DDIM eta, >= 0 (0: deterministic given the seed) */
} tm_options;

/* threads 0, fp32, max_frames 1000, steps 50, cfg -1 (the model's), eta 0. */
TM_API tm_options tm_options_default(void);

typedef struct tm_context tm_context;

/* Called after each sampling step with (steps done, total steps). Return 0 to go on, nonzero
 * to cancel: the call then returns TM_ERR_CANCELLED and leaves `out` unspecified. */
typedef int (*tm_progress_fn)(int step, int total, void* user);

/* Opens a model file (memory-mapped, read-only; the file must stay unchanged while the
 * context is open). options: NULL for tm_options_default(). On success *ctx is the new
 * context; on failure *ctx is NULL and, when `error` is not NULL, a NUL-terminated one-line
 * message (truncated to error_size bytes) is written there. */
TM_API tm_status tm_open_file(const char* path, const tm_options* options, tm_context** ctx,
                              char* error, size_t error_size);
/* The same from a model file held in memory. The bytes are COPIED: the caller may free
 * `data` as soon as the call returns. */
TM_API tm_status tm_open_memory(const void* data, size_t size, const tm_options* options,
                                tm_context** ctx, char* error, size_t error_size);
/* Frees the context and everything it holds. NULL is a no-op. */
TM_API void tm_close(tm_context* ctx);

/* Replaces the options of an open context (precision cannot change: it must equal the one
 * the context was opened with). */
TM_API tm_status tm_set_options(tm_context* ctx, const tm_options* options);
TM_API tm_status tm_get_options(const tm_context* ctx, tm_options* options);

/* The message of the last failed call on ctx ("" when none has failed yet). Valid until the
 * next call on ctx. Never NULL. */
TM_API const char* tm_last_error(const tm_context* ctx);

/* Sizes: the per-person motion features P (262 for InterHuman), the text condition width W
 * (768), and n_texts * frames * 2 * P, the floats tm_generate writes (0 on bad arguments). */
TM_API int tm_motion_dim(const tm_context* ctx);
TM_API int tm_cond_dim(const tm_context* ctx);
TM_API size_t tm_motion_floats(const tm_context* ctx, int n_texts, int frames);

/* Text -> two-person motion. texts: n_texts >= 1 prompts; frames: 1 to options.max_frames;
 * seed: the initial noise (the documented generator of diffusion/rng.h, so equal to
 * `timotion generate --seed`). out: at least tm_motion_floats(ctx, n_texts, frames) floats,
 * receives the denormalized motion (n_texts, frames, 2, P). cb may be NULL. */
TM_API tm_status tm_generate(tm_context* ctx, const char* const* texts, int n_texts, int frames,
                             uint64_t seed, float* out, size_t out_floats, tm_progress_fn cb,
                             void* user);
/* The same, but `out` receives the normalized sample (n_texts, frames, 2 * P) exactly as the
 * sampler returns it (`timotion generate --raw`). */
TM_API tm_status tm_generate_raw(tm_context* ctx, const char* const* texts, int n_texts, int frames,
                                 uint64_t seed, float* out, size_t out_floats, tm_progress_fn cb,
                                 void* user);
/* Texts -> text conditions (n_texts, W) into `out` (at least n_texts * W floats). */
TM_API tm_status tm_encode(tm_context* ctx, const char* const* texts, int n_texts, float* out,
                           size_t out_floats);

/* The library version, "MAJOR.MINOR.PATCH". */
TM_API const char* tm_version(void);
/* A short English name of a status ("invalid argument", ...). Never NULL. */
TM_API const char* tm_status_string(tm_status status);

#ifdef __cplusplus
}
#endif

#endif /* TIMOTION_H */
