/* Puppeteer's C API: the calls of puppeteer.h over opaque handles, for bindings from other
 * languages. Every function returning int gives a pup_status; on failure pup_last_error() holds the
 * message (per thread, valid until the next failing call on that thread). Nothing is printed and
 * nothing is shared between calls. Handles are freed with their _free function (NULL is fine). */
#ifndef PUPPETEER_C_H
#define PUPPETEER_C_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef enum pup_status {
  PUP_OK = 0,
  PUP_INVALID_INPUT = 1, /* bad file, bad argument, NULL handle */
  PUP_CANCELLED = 2,     /* the progress callback returned 0 */
  PUP_INTERNAL = 3,
  PUP_RESOURCE_EXHAUSTED = 4 /* the call does not fit its memory_budget */
} pup_status;

typedef enum pup_detail { PUP_DETAIL_LOW = 0, PUP_DETAIL_MEDIUM = 1, PUP_DETAIL_HIGH = 2 } pup_detail;

typedef struct pup_mesh pup_mesh;
typedef struct pup_rig pup_rig;
typedef struct pup_video pup_video;
typedef struct pup_animation pup_animation;

/* Return 0 to cancel the running call. */
typedef int (*pup_progress_fn)(void* user, const char* stage, float fraction);
/* level: 0 info, 1 warning. */
typedef void (*pup_log_fn)(void* user, int level, const char* message);

typedef struct pup_rig_options {
  int joints;     /* target joint count, 0 = automatic from detail */
  int detail;     /* pup_detail */
  int symmetry;   /* nonzero: pair mirrored limbs */
  int threads;    /* 0 = the calling thread's current setting */
  int max_influences;
  pup_progress_fn progress; /* may be NULL */
  pup_log_fn log;           /* may be NULL */
  void* user;               /* passed to the callbacks */
  uint64_t memory_budget;   /* bytes, 0 = unlimited (see puppeteer.h) */
  int points;               /* neural calls: sampled points, 0 = 8192 */
  int resolution;           /* neural calls: watertight shell grid, 0 = 128 */
} pup_rig_options;

typedef struct pup_animate_options {
  int iterations;    /* optimiser iterations */
  int size;          /* working image size */
  int rgb;           /* nonzero: colour term */
  uint64_t seed;     /* vertex-track sampling */
  int vertex_tracks; /* visible vertices the built-in tracker follows */
  int threads;
  uint64_t memory_budget; /* bytes, 0 = unlimited */
  pup_progress_fn progress; /* stages "tracking", "optimising"; may be NULL */
  pup_log_fn log;
  void* user;
} pup_animate_options;

/* The defaults of the C++ AnimateOptions. */
void pup_animate_options_init(pup_animate_options* options);

/* The defaults of the C++ RigOptions. */
void pup_rig_options_init(pup_rig_options* options);

const char* pup_version(void);
const char* pup_last_error(void);

int pup_mesh_load(const char* path, pup_mesh** out);
void pup_mesh_free(pup_mesh* mesh);
int64_t pup_mesh_num_vertices(const pup_mesh* mesh);
int64_t pup_mesh_num_triangles(const pup_mesh* mesh);
/* [V * 3] xyz, owned by the mesh. */
const float* pup_mesh_positions(const pup_mesh* mesh);

/* options may be NULL (defaults). */
int pup_rig_geometric(const pup_mesh* mesh, const pup_rig_options* options, pup_rig** out);
/* The neural rigger (skeleton generator + skinning network) from two checkpoint files (.pth or
 * safetensors); precision "f32", "bf16" or "int8" (NULL = f32). Only threads, memory_budget,
 * points, resolution and the callbacks of options are used. */
int pup_rig_neural(const pup_mesh* mesh, const char* skeleton_weights, const char* skin_weights,
                   const char* precision, const pup_rig_options* options, pup_rig** out);
/* Weights for a caller's skeleton: joints [J * 3], parents [J] (-1 for the root, parents first),
 * names [J] (NULL = "joint_<j>"). Only threads/max_influences/callbacks of options are used. */
int pup_skin_geometric(const pup_mesh* mesh, int32_t num_joints, const float* joints, const int32_t* parents,
                       const char* const* names, const pup_rig_options* options, pup_rig** out);
/* The skinning network for a caller's skeleton (same arrays as pup_skin_geometric) from a
 * skinning checkpoint; precision NULL = "f32". Only threads, memory_budget, points,
 * resolution and the callbacks of options are used. */
int pup_skin_neural(const pup_mesh* mesh, int32_t num_joints, const float* joints, const int32_t* parents,
                    const char* const* names, const char* skin_weights, const char* precision,
                    const pup_rig_options* options, pup_rig** out);
void pup_rig_free(pup_rig* rig);

int32_t pup_rig_num_joints(const pup_rig* rig);
/* NULL when j is out of range. */
const char* pup_rig_joint_name(const pup_rig* rig, int32_t j);
/* -1 for the root and for j out of range. */
int32_t pup_rig_joint_parent(const pup_rig* rig, int32_t j);
int pup_rig_joint_position(const pup_rig* rig, int32_t j, float xyz[3]);
int64_t pup_rig_num_vertices(const pup_rig* rig);
/* [V * J] row-major, owned by the rig. */
const float* pup_rig_weights(const pup_rig* rig);

/* A frames folder (PNG/JPEG sorted by name); masks_dir and camera_file may be NULL; fps <= 0
 * means 10; max_frames 0 = all. */
int pup_video_load(const char* frames_dir, const char* masks_dir, const char* camera_file, double fps,
                   int max_frames, pup_video** out);
/* Frames in memory: count images of width x height RGBA8 (frames[t] points at width*height*4
 * bytes), camera the front view unless camera_file is given (may be NULL). */
int pup_video_from_rgba(int32_t count, int32_t width, int32_t height, const uint8_t* const* frames,
                        const char* camera_file, double fps, pup_video** out);
void pup_video_free(pup_video* video);
int32_t pup_video_num_frames(const pup_video* video);

/* Fits the rig's per-frame joint rotations and root motion to the video; options may be NULL. */
int pup_animate(const pup_mesh* mesh, const pup_rig* rig, const pup_video* video, const pup_animate_options* options,
                pup_animation** out);
void pup_animation_free(pup_animation* animation);
int32_t pup_animation_num_frames(const pup_animation* animation);
int32_t pup_animation_num_joints(const pup_animation* animation);
double pup_animation_fps(const pup_animation* animation);
/* [T * J * 4] x, y, z, w local rotations and [T * J * 3] local translations, owned by the animation. */
const float* pup_animation_rotations(const pup_animation* animation);
const float* pup_animation_translations(const pup_animation* animation);
/* The rigged GLB with the animation; never over an input. */
int pup_write_animated_glb(const char* path, const pup_mesh* mesh, const pup_rig* rig, const pup_animation* animation);

/* influences <= 0 means 4. */
int pup_write_rigged_glb(const char* path, const pup_mesh* mesh, const pup_rig* rig, int influences);
int pup_write_rig_txt(const char* path, const pup_mesh* mesh, const pup_rig* rig);

#ifdef __cplusplus
}
#endif

#endif
