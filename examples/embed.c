/* Embedding timotion from C: open the model named on the command line, generate one prompt
 * of 40 frames with a progress callback, print a checksum of the motion.
 * Usage: embed MODEL.safetensors ["prompt"] */
#include <stdio.h>
#include <stdlib.h>
#include <timotion.h>

static int progress(int step, int total, void* user) {
  int* calls = (int*)user;
  ++*calls;
  fprintf(stderr, "\rstep %d / %d", step, total);
  if (step == total) fprintf(stderr, "\n");
  return 0; /* nonzero would cancel */
}

int main(int argc, char** argv) {
  if (argc < 2 || argc > 3) {
    fprintf(stderr, "usage: %s MODEL.safetensors [PROMPT]\n", argv[0]);
    return 2;
  }
  const char* text = argc > 2 ? argv[2] : "two people greet each other with a handshake";
  const int frames = 40;
  tm_options opt = tm_options_default();
  opt.steps = 10;
  tm_context* ctx = NULL;
  char err[512];
  tm_status s = tm_open_file(argv[1], &opt, &ctx, err, sizeof err);
  if (s != TM_OK) {
    fprintf(stderr, "embed: %s (%s)\n", err, tm_status_string(s));
    return 1;
  }
  size_t n = tm_motion_floats(ctx, 1, frames);
  float* motion = (float*)malloc(n * sizeof(float));
  if (!motion) {
    tm_close(ctx);
    return 1;
  }
  int calls = 0;
  s = tm_generate(ctx, &text, 1, frames, 42, motion, n, progress, &calls);
  if (s != TM_OK) {
    fprintf(stderr, "embed: %s (%s)\n", tm_last_error(ctx), tm_status_string(s));
    free(motion);
    tm_close(ctx);
    return 1;
  }
  double sum = 0, abs_sum = 0;
  for (size_t i = 0; i < n; ++i) {
    sum += motion[i];
    abs_sum += motion[i] < 0 ? -motion[i] : motion[i];
  }
  printf(
      "timotion %s: %d frames x 2 people x %d features, %d progress calls, checksum %.6f "
      "(sum |x| %.6f)\n",
      tm_version(), frames, tm_motion_dim(ctx), calls, sum, abs_sum);
  free(motion);
  tm_close(ctx);
  return calls == opt.steps ? 0 : 1;
}
