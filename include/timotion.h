/* timotion: two-person text-to-motion diffusion (TIMotion, InterGen) on the CPU. The C API.
 *
 * A model is loaded once and shared; each user of it (a thread, a request) gets a context:
 *
 *   tm_model* model = NULL;
 *   char err[256];
 *   if (tm_model_load_file("model.safetensors", NULL, NULL, &model, err, sizeof err) != TM_OK)
 *     { puts(err); ... }
 *   tm_options o;
 *   tm_options_init(&o);            // defaults, and o.struct_size = sizeof o
 *   o.steps = 50;
 *   tm_context* ctx = NULL;
 *   tm_context_new(model, &o, &ctx, err, sizeof err);
 *   tm_prepare(ctx, 1, 210, NULL, NULL);              // optional: compile ahead of time
 *   size_t n = tm_motion_floats(ctx, 1, 210);          // 1 * 210 * 2 * 262
 *   float* motion = malloc(n * sizeof(float));
 *   const char* text = "two people shake hands";
 *   if (tm_generate(ctx, &text, 1, 210, 0, motion, n, NULL, NULL) != TM_OK)
 *     puts(tm_last_error(ctx));
 *   tm_context_free(ctx);
 *   tm_model_free(model);
 *
 * Rules:
 *   - A model is immutable after load and may be shared by any number of contexts on any
 *     threads. It holds the weights (mapped read-only), the weights derived from them and,
 *     once per precision, the packed matrix-product panels: a second context on a model costs
 *     only its own arena and scratch. Free a model only after every context on it: while
 *     contexts live, tm_model_free refuses with TM_ERR_BUSY and frees nothing.
 *   - A context is used from one thread at a time. A call on a context that is already inside
 *     a call (from its own progress callback, or from a second thread) returns TM_ERR_BUSY and
 *     changes nothing.
 *   - Each call sets OpenMP's thread count of the calling thread to options.threads for its
 *     duration and restores it afterwards. With threads = 1 the library starts no OpenMP team
 *     at all: it runs on the calling thread alone, beside the host's own thread pool. With
 *     threads = 0 it uses OpenMP's default (OMP_NUM_THREADS, else every core): on a machine
 *     the host also keeps busy, give a count, since more threads than free cores slow every
 *     step down (README, "Threads in a host"). Called from inside the host's own OpenMP
 *     parallel region, a call runs on the calling thread alone (no nested team).
 *   - Nothing passed in crashes the library: NULL pointers, bad sizes and bad files give an
 *     error code, and every C++ exception is caught at this boundary.
 *   - A context compiles for the last (batch, steps, guidance on/off) it was asked for and the
 *     longest frame count since; a shorter request runs on it as it is (same bytes as a fresh
 *     compile). tm_prepare does that work ahead of time; the sampling loop allocates nothing.
 *   - The same model, seed, options and thread count give the same bytes on every call, and
 *     the same bytes as `timotion generate` with those settings.
 *   - Strings are UTF-8 and NUL-terminated. Output buffers are owned by the caller.
 *   - The library prints nothing; tm_set_log receives its messages.
 */
#ifndef TIMOTION_H
#define TIMOTION_H

#include <stddef.h>
#include <stdint.h>

#define TIMOTION_VERSION_MAJOR 0
#define TIMOTION_VERSION_MINOR 2
#define TIMOTION_VERSION_PATCH 0

#if defined(_WIN32) || defined(__CYGWIN__)
#if defined(TIMOTION_BUILDING_LIBRARY)
#define TM_API __declspec(dllexport)
#elif defined(TIMOTION_STATIC)
#define TM_API
#else
#define TM_API __declspec(dllimport)
#endif
#elif defined(TIMOTION_BUILDING_LIBRARY)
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
  TM_ERR_INTERNAL = 6, /* a bug: please report the message */
  TM_ERR_BUSY = 7      /* the context is inside a call already; or contexts still use the model */
} tm_status;

typedef enum tm_precision {
  TM_PRECISION_FP32 = 0, /* float32 everywhere (matches the official PyTorch code to 1e-4) */
  TM_PRECISION_BF16 = 1  /* matrix products of bf16 weights and inputs with f32 sums: on AMX
                          * tiles where the CPU has them (and TIMOTION_AMX is not 0), else with
                          * AVX512-BF16, else the same bf16 roundings in f32 arithmetic;
                          * attention runs in bf16 only on AMX (else in f32) */
} tm_precision;

typedef enum tm_sampler {
  TM_SAMPLER_DDIM = 0,    /* DDIM over the official "ddimK" schedule (steps K network calls) */
  TM_SAMPLER_DPMPP_2M = 1 /* DPM-Solver++(2M): steps 1 to 999, K + 1 network calls, no eta,
                           * no in-betweening (README, "Samplers") */
} tm_sampler;

/* What a progress callback is told about. */
typedef enum tm_phase {
  TM_PHASE_LOAD = 0,    /* reading and checking the model file: (0, 1) before, (1, 1) after */
  TM_PHASE_COMPILE = 1, /* packing weights and compiling a program: (kernels made, kernels) */
  TM_PHASE_ENCODE = 2,  /* the text encoder: (0, n) before, (n, n) after */
  TM_PHASE_SAMPLE = 3   /* the sampling loop: (network calls done, calls) */
} tm_phase;

/* Return 0 to go on, nonzero to cancel: the call then returns TM_ERR_CANCELLED, leaves its
 * outputs unspecified and keeps nothing half-made (a cancelled tm_prepare compiles nothing). */
typedef int (*tm_progress_fn)(int phase, int done, int total, void* user);

/* Options of a context. Fill with tm_options_init (which sets struct_size to the size of the
 * struct as the caller's header declares it): the library reads a field only when struct_size
 * covers it, so a client built against an older timotion.h keeps working, and fields added in
 * later versions take their defaults. */
typedef struct tm_options {
  size_t struct_size; /* sizeof(tm_options) of the caller's header: set by tm_options_init */
  int threads;        /* OpenMP threads per call, 0 to 4096; 0: OpenMP's default */
  int precision;      /* a tm_precision; fixed when the context is made */
  int max_frames;     /* frames per motion accepted, 1 to 1000 */
  int steps;          /* sampler steps K (DDIM: the official "ddimK" schedule) */
  float cfg;          /* classifier-free guidance weight 0 to 100; < 0: the model's (3.5) */
  float eta;          /* DDIM eta, 0 to 1 (0: deterministic given the seed) */
  /* ---- 0.2: fields below are optional (read only when struct_size covers them) */
  int sampler; /* a tm_sampler (default TM_SAMPLER_DDIM) */
} tm_options;

/* Fills the first `size` bytes' worth of fields with the defaults: threads 0, fp32,
 * max_frames 1000, steps 50, cfg -1 (the model's), eta 0, DDIM; struct_size = size. */
TM_API void tm_options_init_sized(tm_options* options, size_t size);
#define tm_options_init(o) tm_options_init_sized((o), sizeof *(o))
/* The defaults as a value (of the caller's own tm_options layout). */
static inline tm_options tm_options_default(void) {
  tm_options o;
  tm_options_init(&o);
  return o;
}

typedef struct tm_model tm_model;
typedef struct tm_context tm_context;

/* Loads and validates a model file (memory-mapped, read-only; the file must stay unchanged
 * while the model lives). cb (may be NULL) sees TM_PHASE_LOAD. On success *model is the new
 * model; on failure *model is NULL and, when `error` is not NULL, a NUL-terminated one-line
 * message (truncated to error_size bytes) is written there. */
TM_API tm_status tm_model_load_file(const char* path, tm_progress_fn cb, void* user,
                                    tm_model** model, char* error, size_t error_size);
/* The same from a model file held in memory. The bytes are COPIED: the caller may free `data`
 * as soon as the call returns. */
TM_API tm_status tm_model_load_memory(const void* data, size_t size, tm_progress_fn cb, void* user,
                                      tm_model** model, char* error, size_t error_size);
/* Frees the model. TM_ERR_BUSY (and nothing freed) while contexts on it live. NULL: TM_OK. */
TM_API tm_status tm_model_free(tm_model* model);
/* Sizes of a model: the per-person motion features P (262) and the text condition width (768). */
TM_API int tm_model_motion_dim(const tm_model* model);
TM_API int tm_model_cond_dim(const tm_model* model);

/* A context on a model. options: NULL for the defaults. */
TM_API tm_status tm_context_new(tm_model* model, const tm_options* options, tm_context** ctx,
                                char* error, size_t error_size);
/* Frees the context and everything it holds (not the model). NULL is a no-op. */
TM_API void tm_context_free(tm_context* ctx);

/* Convenience for one model and one context: the context owns the model, tm_close frees both. */
TM_API tm_status tm_open_file(const char* path, const tm_options* options, tm_context** ctx,
                              char* error, size_t error_size);
TM_API tm_status tm_open_memory(const void* data, size_t size, const tm_options* options,
                                tm_context** ctx, char* error, size_t error_size);
/* tm_context_free, and the model too when the context owns it (tm_open_*). */
TM_API void tm_close(tm_context* ctx);

/* Replaces the options of a context (precision cannot change: it must equal the one the
 * context was made with). tm_get_options fills the fields `options->struct_size` covers (set
 * it first, e.g. with tm_options_init). */
TM_API tm_status tm_set_options(tm_context* ctx, const tm_options* options);
TM_API tm_status tm_get_options(const tm_context* ctx, tm_options* options);

/* The message of the last failed call on ctx ("" when none has failed yet). Valid until the
 * next call on ctx. Never NULL. */
TM_API const char* tm_last_error(const tm_context* ctx);

/* Sizes: P (262), the text condition width W (768), and n_texts * frames * 2 * P, the floats of
 * a motion output (0 on bad arguments); the joints output holds n_texts * 2 * frames * 22 * 3. */
TM_API int tm_motion_dim(const tm_context* ctx);
TM_API int tm_cond_dim(const tm_context* ctx);
TM_API size_t tm_motion_floats(const tm_context* ctx, int n_texts, int frames);

/* The memory the context holds itself (the planned arenas and kernel buffers of what it has
 * compiled), in bytes; the model's weights and packed panels, shared, are not counted. */
TM_API size_t tm_context_bytes(const tm_context* ctx);

/* Packs and compiles for `batch` prompts of up to `frames` frames with the context's steps,
 * sampler and guidance, now: a following generation that fits starts sampling at once. cb
 * (may be NULL) sees TM_PHASE_COMPILE and may cancel. */
TM_API tm_status tm_prepare(tm_context* ctx, int batch, int frames, tm_progress_fn cb, void* user);

/* Everything one generation can take. Fill with tm_request_init, then set what you need. */
typedef struct tm_request {
  size_t struct_size;       /* set by tm_request_init */
  const char* const* texts; /* n prompts, or NULL when cond is given */
  const float* cond;        /* (n, W) text conditions (tm_encode) instead of texts, or NULL */
  int n;                    /* prompts or conditions, 1 to 256 */
  int frames;               /* T, 1 to options.max_frames */
  const int* lengths;       /* n frame counts 1..T (a mixed-length batch), or NULL: all T */
  uint64_t seed;           /* the initial noise (diffusion/rng.h's generator), when noise is NULL */
  const float* noise;      /* (n, T, 2P) initial noise x_T, or NULL */
  const float* inbetween;  /* in-betweening: the denormalized (T, 2, P) motion whose ends are
                            * kept (paper, Algorithm 1; n must be 1), or NULL */
  float inbetween_ratio;   /* the kept fraction at each end, [0, 0.5) (default 0.1) */
  tm_progress_fn progress; /* may be NULL */
  void* user;
} tm_request;
TM_API void tm_request_init_sized(tm_request* request, size_t size);
#define tm_request_init(r) tm_request_init_sized((r), sizeof *(r))

/* Where a generation's results go: any of them may be NULL (not wanted). */
typedef struct tm_outputs {
  size_t struct_size;   /* set by tm_outputs_init */
  float* motion;        /* (n, T, 2, P) denormalized motion */
  size_t motion_floats; /* capacity of motion, at least n * T * 2 * P */
  float* raw;           /* (n, T, 2P) the normalized sample, as the sampler returns it */
  size_t raw_floats;
  float* joints; /* (n, 2, T, 22, 3) joint positions in metres (motion[..., :66]) */
  size_t joints_floats;
} tm_outputs;
TM_API void tm_outputs_init_sized(tm_outputs* outputs, size_t size);
#define tm_outputs_init(o) tm_outputs_init_sized((o), sizeof *(o))

/* One generation: the request's condition, noise and options through the context's sampler
 * into the outputs. Frames past an item's length are zero. */
TM_API tm_status tm_run(tm_context* ctx, const tm_request* request, tm_outputs* outputs);

/* Shorthands of tm_run. Text -> denormalized motion (n_texts, frames, 2, P) into `out` (at least
 * tm_motion_floats(ctx, n_texts, frames) floats); seed: the initial noise, as
 * `timotion generate --seed`. cb may be NULL. */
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

/* ---- Animation out (docs/motion-format.md): one person of one denormalized motion
 * (frames, 2, P), as `timotion generate --bvh / --smpl` writes it. */
typedef enum tm_export_format {
  TM_EXPORT_BVH = 0,     /* BVH text: 22 SMPL joints, 30 fps, metres, Y up */
  TM_EXPORT_SMPL_NPZ = 1 /* AMASS-style SMPL-H .npz: poses (T, 156), trans, betas, gender, fps */
} tm_export_format;
#define TM_EXPORT_FOOT_LOCK 1        /* pin feet where their contact features are > 0.5 */
#define TM_EXPORT_TEMPLATE_LENGTHS 2 /* the SMPL template's bone lengths, not the motion's */
/* Writes the file's bytes into out (capacity bytes) and their count into *size. With out NULL
 * (or too small: TM_ERR_INVALID_ARGUMENT) only *size is set, so call once to learn the size.
 * person: 0 or 1. error (may be NULL) receives a one-line message on failure (non-finite motion,
 * bad arguments). */
TM_API tm_status tm_export(const float* motion, int frames, int person, int format, int flags,
                           void* out, size_t capacity, size_t* size, char* error,
                           size_t error_size);

/* ---- The evaluator (InterGen's InterCLIP; a context on an evaluator model, README
 * "Evaluation"). Motion -> embeddings: motion (n, frames, 2 * P) denormalized (generate's
 * (n, frames, 2, P) output as it is); lengths: n valid frame counts 1..frames, or NULL (all).
 * out: at least n * 512 floats, receives (n, 512). */
TM_API tm_status tm_embed_motion(tm_context* ctx, const float* motion, int n, int frames,
                                 const int* lengths, float* out, size_t out_floats);
/* Texts -> evaluator text embeddings (n_texts, 512) into out (at least n_texts * 512 floats). */
TM_API tm_status tm_embed_text(tm_context* ctx, const char* const* texts, int n_texts, float* out,
                               size_t out_floats);

/* The library's messages (what it compiled, for what; notices about a model), one line each
 * without a newline, from any thread; NULL turns them off (the default: the library prints
 * nothing). level: 0 info, 1 warning. */
typedef void (*tm_log_fn)(int level, const char* message, void* user);
TM_API void tm_set_log(tm_log_fn fn, void* user);

/* The library version, "MAJOR.MINOR.PATCH" (the TIMOTION_VERSION_* it was built with). */
TM_API const char* tm_version(void);
/* A short English name of a status ("invalid argument", ...). Never NULL. */
TM_API const char* tm_status_string(tm_status status);

#ifdef __cplusplus
}
#endif

#endif /* TIMOTION_H */
