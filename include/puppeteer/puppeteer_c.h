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
  PUP_INTERNAL = 3
} pup_status;

typedef enum pup_detail { PUP_DETAIL_LOW = 0, PUP_DETAIL_MEDIUM = 1, PUP_DETAIL_HIGH = 2 } pup_detail;

typedef struct pup_mesh pup_mesh;
typedef struct pup_rig pup_rig;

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
} pup_rig_options;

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
 * safetensors); precision "f32", "bf16" or "int8" (NULL = f32). Only threads and the callbacks of
 * options are used. */
int pup_rig_neural(const pup_mesh* mesh, const char* skeleton_weights, const char* skin_weights,
                   const char* precision, const pup_rig_options* options, pup_rig** out);
/* Weights for a caller's skeleton: joints [J * 3], parents [J] (-1 for the root, parents first),
 * names [J] (NULL = "joint_<j>"). Only threads/max_influences/callbacks of options are used. */
int pup_skin_geometric(const pup_mesh* mesh, int32_t num_joints, const float* joints, const int32_t* parents,
                       const char* const* names, const pup_rig_options* options, pup_rig** out);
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

/* influences <= 0 means 4. */
int pup_write_rigged_glb(const char* path, const pup_mesh* mesh, const pup_rig* rig, int influences);
int pup_write_rig_txt(const char* path, const pup_mesh* mesh, const pup_rig* rig);

#ifdef __cplusplus
}
#endif

#endif
