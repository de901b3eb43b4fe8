// `puppeteer train skeleton|skin --data <dir> --config <json> -o <run_dir> [--resume]`: trains the
// skeleton generator or the skinning network on a folder of rigged assets (train/).
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>

#include "cli/commands.h"
#include "cli/options.h"
#include "core/error.h"
#include "train/config.h"
#include "train/dataset.h"
#include "train/loop.h"
#include "train/skeleton_trainer.h"
#include "train/skin_trainer.h"

namespace fs = std::filesystem;

namespace pup::cli {

namespace {

const char* kUsage =
    "usage: puppeteer train skeleton|skin --data <dir> --config <config.json> -o <run_dir> [options]\n"
    "\n"
    "Trains the skeleton generator (joint tokens) or the skinning network on a folder of rigged\n"
    "glTF/GLB files (and RigNet .txt + .obj pairs). Samples, augmentation and checkpoints are\n"
    "deterministic in the seed; a resumed run continues bit for bit. Sample configurations:\n"
    "train/configs/*.json.\n"
    "\n"
    "options:\n"
    "  --data DIR             folder of rigged assets (required)\n"
    "  --config FILE          JSON: model.*, data.*, train.*, augment.* (required)\n"
    "  -o, --output DIR       run directory: config.json, log.jsonl, ckpt_*.safetensors, last.safetensors\n"
    "  --resume               continue from <run_dir>/last.safetensors\n"
    "  --init FILE            start from pretrained weights (.pth or safetensors), e.g. an official checkpoint\n"
    "  --steps N              override train.steps\n"
    "  --cache DIR            preprocessed-sample cache (default <run_dir>/cache)\n"
    "  --seed N               override train.seed\n"
    "  --threads N            worker threads (default: all cores)\n"
    "  --quiet                no progress lines\n"
    "\n"
    "exit codes: 0 ok, 1 usage, 2 bad input, 3 internal error\n";

}  // namespace

int run_train(int argc, char** argv) {
  std::string what, data, config, run_dir, init, cache;
  bool resume = false, quiet = false;
  int64_t steps = -1;
  std::optional<uint64_t> seed;
  int rc = parse_or_usage(kUsage, [&] {
    OptionParser p("train", argc, argv);
    while (p.next()) {
      if (p.is("--data")) data = p.value();
      else if (p.is("--config")) config = p.value();
      else if (p.is("--resume")) resume = true;
      else if (p.is("--init")) init = p.value();
      else if (p.is("--steps")) steps = p.int_value(1);
      else if (p.is("--cache")) cache = p.value();
      else p.unknown();
    }
    if (p.help) return false;
    p.expect_positional(1, 1, "the model to train (skeleton or skin)");
    what = p.positional[0];
    if (what != "skeleton" && what != "skin") p.fail("the model to train: got '" + what + "', expected skeleton or skin");
    if (data.empty() || config.empty() || p.output.empty()) p.fail("needs --data, --config and -o");
    run_dir = p.output;
    seed = p.seed;
    quiet = p.quiet;
    return true;
  });
  if (rc >= 0) return rc;

  train::FlatConfig cfg = train::read_flat_json(config);
  if (steps > 0) cfg["train.steps"] = std::to_string(steps);
  if (seed) cfg["train.seed"] = std::to_string(*seed);
  fs::create_directories(run_dir);
  const std::string last = (fs::path(run_dir) / "last.safetensors").string();
  PUP_CHECK(!resume || fs::exists(last), "train", "--resume: no checkpoint '", last, "'");
  const std::string cfg_json = train::flat_to_json(cfg);
  {
    std::ofstream f(fs::path(run_dir) / "config.json");
    f << cfg_json << "\n";
  }

  train::LoopOptions lo = train::loop_options_from(train::sub_config(cfg, "train"));
  lo.run_dir = run_dir;
  lo.quiet = quiet;
  train::DataOptions dopt;
  train::FlatConfig dc = train::sub_config(cfg, "data");
  dopt.num_points = train::config_int(dc, "num_points", dopt.num_points);
  dopt.watertight = train::config_bool(dc, "watertight", dopt.watertight);
  dopt.resolution = train::config_int(dc, "resolution", dopt.resolution);
  dopt.seed = uint64_t(train::config_int(dc, "seed", 0));
  dopt.cache_dir = cache.empty() ? (fs::path(run_dir) / "cache").string() : cache;
  if (init.empty()) init = train::config_string(cfg, "train.init", "");

  train::FlatConfig model = train::sub_config(cfg, "model");
  nn::SkeletonGPTConfig scfg;
  nn::SkinningModelConfig kcfg;
  if (what == "skeleton") {
    scfg = train::skeleton_model_config(model);
    dopt.max_joints = scfg.decoder.max_groups;
  } else {
    kcfg = train::skin_model_config(model);
    dopt.max_joints = kcfg.net.max_joints;
  }

  auto t0 = std::chrono::steady_clock::now();
  train::Dataset dataset(data, dopt);
  for (const std::string& s : dataset.skipped()) std::fprintf(stderr, "warning: skipped %s\n", s.c_str());
  PUP_CHECK(dataset.size() > 0, "train", "--data '", data, "': no usable rigged asset");
  if (!quiet)
    std::fprintf(stderr, "[train %s] %lld samples (%lld from the cache) in %.1f s\n", what.c_str(),
                 (long long)dataset.size(), (long long)dataset.cache_hits(),
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());

  std::unique_ptr<train::Task> task;
  if (what == "skeleton")
    task = std::make_unique<train::SkeletonTask>(dataset, scfg, train::skeleton_train_options_from(cfg), lo.seed,
                                                 lo.init_std);
  else
    task = std::make_unique<train::SkinTask>(dataset, kcfg, train::skin_train_options_from(cfg), lo.seed, lo.init_std);
  if (!init.empty() && !resume) train::init_from_weights(task->registry(), init);

  train::Trainer trainer(*task, lo, resume ? last : "");
  trainer.config_json = cfg_json;
  std::vector<train::StepRecord> rec = trainer.run();
  std::map<std::string, double> ev = trainer.last_eval();
  std::printf("train %s: %lld steps (to %lld), ", what.c_str(), (long long)rec.size(), (long long)trainer.steps_done());
  if (!rec.empty()) std::printf("loss %.5f -> %.5f, ", rec.front().loss, rec.back().loss);
  std::printf("%.3g samples/s", trainer.samples_per_second());
  for (const auto& [k, v] : ev) std::printf(", %s %.4g", k.c_str(), v);
  std::printf("; checkpoints in %s\n", run_dir.c_str());
  return 0;
}

}  // namespace pup::cli
