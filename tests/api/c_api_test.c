/* ctest cli.api_c: drives the C API from C. Arguments: <mesh.glb> <scratch dir prefix>. Exit 0 on
 * success; every failed check prints what it saw. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "puppeteer/puppeteer_c.h"

static int failures = 0;

#define EXPECT(cond)                                                        \
  do {                                                                      \
    if (!(cond)) {                                                          \
      fprintf(stderr, "%s:%d: check failed: %s (last error: %s)\n", __FILE__, __LINE__, #cond, \
              pup_last_error());                                            \
      ++failures;                                                           \
    }                                                                       \
  } while (0)

struct counter {
  int calls;
  int stop_after; /* cancel on this call; 0 = never */
  float last;
};

static int on_progress(void* user, const char* stage, float fraction) {
  struct counter* c = (struct counter*)user;
  ++c->calls;
  c->last = fraction;
  (void)stage;
  return !(c->stop_after > 0 && c->calls >= c->stop_after);
}

static long file_size(const char* path) {
  FILE* f = fopen(path, "rb");
  long n;
  if (!f) return -1;
  fseek(f, 0, SEEK_END);
  n = ftell(f);
  fclose(f);
  return n;
}

int main(int argc, char** argv) {
  char glb[4096], txt[4096];
  pup_mesh* mesh = NULL;
  pup_rig* rig = NULL;
  pup_rig* skinned = NULL;
  pup_rig_options o;
  struct counter progress = {0, 0, 0.0f};
  int32_t j, nj, roots = 0;
  int64_t v, nv;
  const float* w;

  if (argc != 3 && argc != 5) {
    fprintf(stderr, "usage: test_api_c <mesh.glb> <output prefix> [<skeleton ckpt> <skin ckpt>]\n");
    return 2;
  }
  snprintf(glb, sizeof glb, "%s_rigged.glb", argv[2]);
  snprintf(txt, sizeof txt, "%s_rig.txt", argv[2]);
  remove(glb);

  EXPECT(strcmp(pup_version(), "0.1.0") == 0);

  /* Errors come back as a status and a message naming the file. */
  EXPECT(pup_mesh_load("/nonexistent/mesh.obj", &mesh) == PUP_INVALID_INPUT);
  EXPECT(mesh == NULL);
  EXPECT(strstr(pup_last_error(), "/nonexistent/mesh.obj") != NULL);
  EXPECT(pup_mesh_load(NULL, &mesh) == PUP_INVALID_INPUT);
  EXPECT(pup_rig_geometric(NULL, NULL, &rig) == PUP_INVALID_INPUT);

  EXPECT(pup_mesh_load(argv[1], &mesh) == PUP_OK);
  if (!mesh) return 1;
  nv = pup_mesh_num_vertices(mesh);
  EXPECT(nv == 527);
  EXPECT(pup_mesh_num_triangles(mesh) == 542);
  EXPECT(pup_mesh_positions(mesh) != NULL && isfinite(pup_mesh_positions(mesh)[3 * nv - 1]));

  /* Cancelling from the first progress report stops the job. */
  pup_rig_options_init(&o);
  o.threads = 1;
  o.progress = on_progress;
  o.user = &progress;
  progress.stop_after = 1;
  EXPECT(pup_rig_geometric(mesh, &o, &rig) == PUP_CANCELLED);
  EXPECT(rig == NULL);
  EXPECT(progress.calls == 1);
  EXPECT(strstr(pup_last_error(), "cancelled") != NULL);

  progress.calls = 0;
  progress.stop_after = 0;
  o.threads = 2;
  EXPECT(pup_rig_geometric(mesh, &o, &rig) == PUP_OK);
  if (!rig) return 1;
  EXPECT(progress.calls > 2);
  EXPECT(progress.last == 1.0f);
  nj = pup_rig_num_joints(rig);
  EXPECT(nj > 5);
  EXPECT(pup_rig_num_vertices(rig) == nv);
  for (j = 0; j < nj; ++j) {
    EXPECT(pup_rig_joint_name(rig, j) != NULL);
    EXPECT(pup_rig_joint_parent(rig, j) < j);
    if (pup_rig_joint_parent(rig, j) < 0) ++roots;
  }
  EXPECT(roots == 1);
  EXPECT(pup_rig_joint_name(rig, nj) == NULL);
  w = pup_rig_weights(rig);
  EXPECT(w != NULL);
  for (v = 0; w && v < nv; ++v) {
    double s = 0;
    for (j = 0; j < nj; ++j) s += w[v * nj + j];
    if (fabs(s - 1.0) > 1e-4) {
      EXPECT(fabs(s - 1.0) <= 1e-4);
      break;
    }
  }

  /* Skinning the rig's own skeleton again through the explicit-skeleton call gives the same weights. */
  {
    float* joints = (float*)malloc(sizeof(float) * 3 * (size_t)nj);
    int32_t* parents = (int32_t*)malloc(sizeof(int32_t) * (size_t)nj);
    const char** names = (const char**)malloc(sizeof(char*) * (size_t)nj);
    for (j = 0; j < nj; ++j) {
      EXPECT(pup_rig_joint_position(rig, j, joints + 3 * j) == PUP_OK);
      parents[j] = pup_rig_joint_parent(rig, j);
      names[j] = pup_rig_joint_name(rig, j);
    }
    EXPECT(pup_skin_geometric(mesh, nj, joints, parents, names, &o, &skinned) == PUP_OK);
    if (skinned) EXPECT(memcmp(pup_rig_weights(skinned), w, sizeof(float) * (size_t)(nv * nj)) == 0);
    parents[0] = 0; /* a cycle is rejected with a message */
    {
      pup_rig* rejected = NULL; /* its own handle: a failed call must not cost us `skinned` */
      EXPECT(pup_skin_geometric(mesh, nj, joints, parents, NULL, &o, &rejected) == PUP_INVALID_INPUT);
      EXPECT(rejected == NULL);
    }
    EXPECT(strlen(pup_last_error()) > 0);
    EXPECT(pup_rig_joint_position(rig, nj, joints) == PUP_INVALID_INPUT);
    free(joints);
    free(parents);
    free((void*)names);
  }

  EXPECT(pup_write_rigged_glb(glb, mesh, rig, 4) == PUP_OK);
  EXPECT(file_size(glb) > 1000);
  EXPECT(pup_write_rig_txt(txt, mesh, rig) == PUP_OK);
  EXPECT(file_size(txt) > 100);
  /* The writer never replaces its input. */
  EXPECT(pup_write_rigged_glb(argv[1], mesh, rig, 4) == PUP_INVALID_INPUT);

  /* The neural rigger: a missing checkpoint is an error naming it; with the tiny fixture
   * checkpoints (argv[3], argv[4], skipped when absent) it rigs the mesh. */
  {
    pup_rig* neural = NULL;
    EXPECT(pup_rig_neural(mesh, "/nonexistent/skeleton.pth", "/nonexistent/skin.pth", NULL, NULL, &neural) ==
           PUP_INVALID_INPUT);
    EXPECT(neural == NULL);
    EXPECT(strstr(pup_last_error(), "/nonexistent/skeleton.pth") != NULL);
    FILE* f3 = argc > 4 ? fopen(argv[3], "rb") : NULL;
    FILE* f4 = argc > 4 ? fopen(argv[4], "rb") : NULL;
    if (f3 && f4) {
      float joints[8 * 3];
      int32_t parents[8];
      pup_rig* skin8 = NULL;
      EXPECT(pup_rig_neural(mesh, argv[3], argv[4], "bf16", NULL, &neural) == PUP_OK);
      if (neural) EXPECT(pup_rig_num_joints(neural) >= 2);
      pup_rig_free(neural);
      /* The skinning network alone on the first 8 joints of the geometric rig. */
      for (j = 0; j < 8 && j < nj; ++j) {
        EXPECT(pup_rig_joint_position(rig, j, joints + 3 * j) == PUP_OK);
        parents[j] = pup_rig_joint_parent(rig, j);
      }
      {
        pup_rig_options small;
        pup_rig_options_init(&small);
        EXPECT(small.points == 0 && small.resolution == 0 && small.memory_budget == 0);
        small.points = 512;
        small.resolution = 48;
        EXPECT(pup_skin_neural(mesh, 8, joints, parents, NULL, argv[4], NULL, &small, &skin8) == PUP_OK);
      }
      if (skin8) {
        double s = 0;
        EXPECT(pup_rig_num_joints(skin8) == 8);
        for (j = 0; j < 8; ++j) s += pup_rig_weights(skin8)[j];
        EXPECT(fabs(s - 1.0) < 1e-4);
      }
      pup_rig_free(skin8);
      EXPECT(pup_skin_neural(mesh, 8, joints, parents, NULL, "/nonexistent/skin.pth", NULL, NULL, &skin8) ==
             PUP_INVALID_INPUT);
      /* A budget of 1 MiB cannot hold a model: refused before any work, with the reason. */
      {
        pup_rig_options tight;
        pup_rig_options_init(&tight);
        tight.memory_budget = 1u << 20;
        EXPECT(pup_skin_neural(mesh, 8, joints, parents, NULL, argv[4], NULL, &tight, &skin8) == PUP_RESOURCE_EXHAUSTED);
        EXPECT(strstr(pup_last_error(), "needs about") != NULL);
        EXPECT(skin8 == NULL);
      }
    } else {
      printf("c api: neural rigger skipped (no fixture checkpoints)\n");
    }
    if (f3) fclose(f3);
    if (f4) fclose(f4);
  }

  /* Animation from the crow clip's first frames (its folder is found beside the fixtures). */
  if (argc > 4) {
    char base[2048], frames[4096], camera[4096], anim_glb[4096];
    const char* cut = strstr(argv[3], "fixtures/");
    FILE* cam = NULL;
    if (cut && (size_t)(cut - argv[3]) < sizeof base) {
      memcpy(base, argv[3], (size_t)(cut - argv[3]));
      base[cut - argv[3]] = 0;
      snprintf(frames, sizeof frames, "%sclips/0AD_crow_flight/frames", base);
      snprintf(camera, sizeof camera, "%sclips/0AD_crow_flight/camera.json", base);
      snprintf(anim_glb, sizeof anim_glb, "%s_animated.glb", argv[2]);
      cam = fopen(camera, "rb");
    }
    if (cam) {
      pup_video* video = NULL;
      pup_animation* anim = NULL;
      pup_animate_options ao;
      fclose(cam);
      EXPECT(pup_video_load("/nonexistent/frames", NULL, NULL, 0, 0, &video) == PUP_INVALID_INPUT);
      EXPECT(strstr(pup_last_error(), "/nonexistent/frames") != NULL);
      EXPECT(pup_video_load(frames, NULL, camera, 10, 2, &video) == PUP_OK);
      EXPECT(pup_video_num_frames(video) == 2);
      pup_animate_options_init(&ao);
      EXPECT(ao.iterations == 200 && ao.size == 256 && ao.rgb == 1);
      ao.iterations = 3;
      ao.size = 32;
      ao.vertex_tracks = 20;
      ao.threads = 1;
      ao.progress = on_progress;
      ao.user = &progress;
      progress.calls = 0;
      progress.stop_after = 1;
      EXPECT(pup_animate(mesh, rig, video, &ao, &anim) == PUP_CANCELLED);
      EXPECT(anim == NULL);
      progress.calls = 0;
      progress.stop_after = 0;
      EXPECT(pup_animate(mesh, rig, video, &ao, &anim) == PUP_OK);
      if (anim) {
        EXPECT(pup_animation_num_frames(anim) == 2);
        EXPECT(pup_animation_num_joints(anim) == nj);
        EXPECT(pup_animation_fps(anim) == 10.0);
        EXPECT(fabs(pup_animation_rotations(anim)[3] - 1.0f) < 1e-5); /* frame 0: rest pose */
        EXPECT(pup_animation_translations(anim) != NULL);
        EXPECT(progress.last == 1.0f);
        remove(anim_glb);
        EXPECT(pup_write_animated_glb(anim_glb, mesh, rig, anim) == PUP_OK);
        EXPECT(file_size(anim_glb) > file_size(glb));
        EXPECT(pup_write_animated_glb(argv[1], mesh, rig, anim) == PUP_INVALID_INPUT);
      }
      pup_animation_free(anim);
      pup_video_free(video);
      {
        /* Frames in memory: one frame is not a video. */
        static uint8_t pixels[16 * 16 * 4];
        const uint8_t* one[1] = {pixels};
        pup_video* single = NULL;
        EXPECT(pup_video_from_rgba(1, 16, 16, one, NULL, 10, &single) == PUP_OK);
        EXPECT(pup_animate(mesh, rig, single, NULL, &anim) == PUP_INVALID_INPUT);
        EXPECT(strstr(pup_last_error(), "at least 2") != NULL);
        pup_video_free(single);
      }
    } else {
      printf("c api: animation skipped (no clips beside the fixtures)\n");
    }
  }

  pup_rig_free(skinned);
  pup_rig_free(rig);
  pup_mesh_free(mesh);
  pup_mesh_free(NULL);
  if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
  else printf("c api: %d joints on %lld vertices, wrote %s\n", (int)nj, (long long)nv, glb);
  return failures ? 1 : 0;
}
