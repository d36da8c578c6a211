// `nanotune experiment table1|set-size|methods|losses|table2 --data DIR --out DIR`:
// the paper's experiments on the simulated benchmark (docs/experiments.md).
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/experiments/experiment.h"
#include "core/experiments/runner.h"

namespace nanotune::apps {
namespace {

namespace fs = std::filesystem;

struct ExperimentFlags {
  std::string data, out, model, real_world_model;
  std::vector<int> subjects = {1, 2, 3};
  int folds = 3, epochs = 5, threads = 2;
  uint64_t seed = 0;
  bool quick = false, no_real_world = false, training_progress = false;
  CLI::Option* epochs_option = nullptr;
  CLI::Option* folds_option = nullptr;
};

void AddFlags(CLI::App& app, experiments::ExperimentKind kind, ExperimentFlags& f) {
  app.add_option("--data", f.data, "Folder of `nanotune simulate --preset paper` (field_subject<N>.lcmlog)")->required();
  app.add_option("--out", f.out, "Output folder; the experiment writes OUT/<experiment>/")->required();
  app.add_option("--model", f.model, "Sim-pretrained start model")->capture_default_str();
  f.folds_option = app.add_option("--folds", f.folds, "Folds (random 128 s segments) per subject")->capture_default_str()->check(IntegerIn(1, 1000));
  app.add_option("--subjects", f.subjects, "Subjects, comma-separated (e.g. 1,2)")->delimiter(',')->capture_default_str()
      ->check(IntegerIn(1, 3));
  f.epochs_option = app.add_option("--epochs", f.epochs, "Fine-tuning epochs")->capture_default_str()->check(IntegerIn(1, 100000));
  AddSeedOption(app, f.seed, "Seed of folds, shuffling, augmentation and dropout");
  AddThreadsOption(app, f.threads);
  app.add_flag("--quick", f.quick, "Smoke run: fewer grid points, 1 fold, 2 epochs unless --folds/--epochs are given");
  app.add_flag("--training-progress", f.training_progress, "Show the trainer's per-batch progress line");
  if (kind != experiments::ExperimentKind::kTable1) return;
  app.add_option("--real-world-model", f.real_world_model,
                 "The real-world PULP-Frontnet for reference row A (default: the shared one, when present)");
  app.add_flag("--no-real-world", f.no_real_world, "Leave out the real-world reference row");
}

// One experiment's subcommand: its flags, and the runner.
CommandRunner SetupOne(experiments::ExperimentKind kind, CLI::App& app) {
  auto f = std::make_shared<ExperimentFlags>();
  f->model = (fs::path(NANOTUNE_SOURCE_DIR) / "models" / "frontnet_sim.onnx").string();
  AddFlags(app, kind, *f);
  return [kind, f]() {
    experiments::RunnerOptions options;
    options.data_dir = f->data;
    options.out_dir = f->out;
    options.model_path = f->model;
    options.subjects = f->subjects;
    options.protocol.folds = f->quick && f->folds_option->count() == 0 ? 1 : f->folds;
    options.epochs = f->quick && f->epochs_option->count() == 0 ? 2 : f->epochs;
    options.seed = f->seed;
    options.threads = f->threads;
    options.training_progress = f->training_progress;
    experiments::GridOptions grid;
    grid.quick = f->quick;
    grid.segment_s = options.protocol.segment_s;
    if (kind == experiments::ExperimentKind::kTable1 && !f->no_real_world) {
      const std::string shared = (fs::path(NANOTUNE_SHARED_DIR) / "models" / "frontnet160x32.onnx").string();
      options.real_world_model_path = !f->real_world_model.empty() ? f->real_world_model
                                      : fs::is_regular_file(shared) ? shared
                                                                    : "";
      grid.real_world_model = !options.real_world_model_path.empty();
      if (!grid.real_world_model) std::cerr << "table1: no real-world model at " << shared << "; row A left out\n";
    }
    const experiments::RunnerReport report = experiments::RunExperiment(experiments::MakeExperiment(kind, grid), options);
    std::cerr << "results: " << report.results_csv << "\n";
    return 0;
  };
}

CommandRunner SetupExperiment(CLI::App& app) {
  std::vector<CommandInfo> commands;
  for (experiments::ExperimentKind kind : experiments::AllExperiments()) {
    commands.push_back({std::string(experiments::ToString(kind)), experiments::MakeExperiment(kind).title,
                        [kind](CLI::App& sub) { return SetupOne(kind, sub); }});
  }
  return AddSubcommands(app, commands);
}

NANOTUNE_REGISTER_COMMAND("experiment", "Reproduce the paper's tables and figures on the simulated benchmark",
                          SetupExperiment);

}  // namespace
}  // namespace nanotune::apps
