// `nanotune experiment table1|set-size|methods|losses|table2|sweep --data DIR --out DIR`:
// the paper's experiments on the simulated benchmark, and hyper-parameter and seed
// sweeps (docs/experiments.md). Under `mpirun -n N` (or `srun`) the runs are spread
// over the ranks and rank 0 writes the same files as a single process would.
#include <filesystem>
#include <iostream>
#include <memory>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "apps/nanotune/data_dir.h"
#include "apps/nanotune/int8_runs.h"
#include "core/data/label_setup.h"
#include "core/experiments/experiment.h"
#include "core/experiments/mpi_ranks.h"
#include "core/experiments/runner.h"

namespace nanotune::apps {
namespace {

namespace fs = std::filesystem;

struct ExperimentFlags {
  std::string data, out, model, real_world_model, precision = "fp32", flights = "field";
  std::vector<int> subjects = {1, 2, 3};
  int folds = 3, epochs = 5, threads = 2, gap_frames = 100;
  double segment_s = 128.0;
  uint64_t seed = 0;
  std::vector<uint64_t> seeds;
  bool quick = false, no_real_world = false, training_progress = false;
  CLI::Option* epochs_option = nullptr;
  CLI::Option* folds_option = nullptr;
  // sweep's axes, as typed
  std::vector<std::string> methods = {"all"}, labels = {"ideal"};
  std::vector<int> sizes = {512}, epochs_list = {5};
  std::vector<double> rates = {4.0}, lrs = {1e-3}, lambda_scs = {1.0}, dts = {2.0};
};

void AddFlags(CLI::App& app, experiments::ExperimentKind kind, ExperimentFlags& f) {
  const bool sweep = kind == experiments::ExperimentKind::kSweep;
  app.add_option("--data", f.data, "Folder of `nanotune simulate --preset paper` (field_subject<N>.lcmlog)")->required();
  app.add_option("--flights", f.flights,
                 "Which of the preset's flights: field (field_subject<N>) or sim2real (sim2real_subject<N>, the "
                 "paper's regime)")
      ->capture_default_str()->check(CLI::IsMember({"field", "sim2real"}));
  app.add_option("--out", f.out, "Output folder; the experiment writes OUT/<experiment>/ (OUT/<experiment>-int8/ with --precision int8)")->required();
  app.add_option("--model", f.model, "Sim-pretrained start model")->capture_default_str();
  f.folds_option = app.add_option("--folds", f.folds, "Folds (random segments) per subject and seed")
                       ->capture_default_str()->check(IntegerIn(1, 1000));
  app.add_option("--subjects", f.subjects, "Subjects, comma-separated (e.g. 1,2)")->delimiter(',')->capture_default_str()
      ->check(IntegerIn(1, 3));
  if (sweep) {
    app.add_option("--epochs", f.epochs_list, "Fine-tuning epochs (a list sweeps them)")->delimiter(',')
        ->capture_default_str()->check(IntegerIn(1, 100000));
  } else {
    f.epochs_option = app.add_option("--epochs", f.epochs, "Fine-tuning epochs")->capture_default_str()
                          ->check(IntegerIn(1, 100000));
  }
  auto* seed = AddSeedOption(app, f.seed, "Seed of folds, shuffling, augmentation and dropout");
  app.add_option("--seeds", f.seeds, "A seed sweep: the whole grid once per seed, comma-separated (instead of --seed)")
      ->delimiter(',')->excludes(seed)->check(Seed());
  AddThreadsOption(app, f.threads)->description("Threads (per MPI rank)");
  app.add_option("--segment-s", f.segment_s, "Fine-tuning segment per fold, s (the paper: 128)")
      ->capture_default_str()->check(RealIn(1.0, 100000.0));
  app.add_option("--gap-frames", f.gap_frames, "Frames discarded on each side of the segment (the paper: 100)")
      ->capture_default_str()->check(IntegerIn(0, 100000));
  if (!sweep) app.add_flag("--quick", f.quick, "Smoke run: fewer grid points, 1 fold, 2 epochs unless --folds/--epochs are given");
  app.add_flag("--training-progress", f.training_progress, "Show the trainer's per-batch progress line");
  app.add_option("--precision", f.precision,
                 "fp32, or int8: every run on the integer GAP8 path, quantized on the frames the drone has "
                 "(writes OUT/<experiment>-int8/; docs/quant.md)")
      ->capture_default_str()->check(CLI::IsMember({"fp32", "int8"}));
  if (sweep) {
    app.add_option("--methods", f.methods, "Fine-tuning methods (all, bn, fc, bias, bias_fc)")->delimiter(',')->capture_default_str();
    app.add_option("--labels", f.labels, "Label setups (ideal, sc-perfect, ..., t32+sc, t32+sc128)")->delimiter(',')->capture_default_str();
    app.add_option("--sizes", f.sizes, "Fine-tuning set sizes, frames")->delimiter(',')->capture_default_str();
    app.add_option("--rates", f.rates, "Acquisition rates, Hz")->delimiter(',')->capture_default_str();
    app.add_option("--lr", f.lrs, "Learning rates")->delimiter(',')->capture_default_str();
    app.add_option("--lambda-sc", f.lambda_scs, "State-consistency loss weights (state-consistency labels only)")
        ->delimiter(',')->capture_default_str();
    app.add_option("--dt", f.dts, "State-consistency time deltas, s (state-consistency labels only)")
        ->delimiter(',')->capture_default_str();
  }
  if (kind != experiments::ExperimentKind::kTable1) return;
  app.add_option("--real-world-model", f.real_world_model,
                 "The real-world PULP-Frontnet for reference row A (default: the shared one, when present)");
  app.add_flag("--no-real-world", f.no_real_world, "Leave out the real-world reference row");
}

experiments::SweepAxes SweepFromFlags(const ExperimentFlags& f) {
  experiments::SweepAxes axes;
  axes.methods.clear();
  for (const std::string& m : f.methods) axes.methods.push_back(nn::ParseFineTuneMode(m));
  axes.labels.clear();
  for (const std::string& l : f.labels) axes.labels.push_back(data::ParseLabelSetup(l));
  axes.sizes = f.sizes;
  axes.rates_hz = f.rates;
  axes.lrs = f.lrs;
  axes.epochs = f.epochs_list;
  axes.lambda_scs = f.lambda_scs;
  axes.dts_s = f.dts;
  return axes;
}

// One experiment's subcommand: its flags, and the runner.
CommandRunner SetupOne(experiments::ExperimentKind kind, CLI::App& app) {
  auto f = std::make_shared<ExperimentFlags>();
  f->model = ShippedModelPath().string();
  AddFlags(app, kind, *f);
  return [kind, f]() {
    // Opened first, so that every rank parses, checks and fails alike.
    const std::unique_ptr<experiments::Ranks> ranks = experiments::StartMpiIfLaunched();
    const bool root = ranks == nullptr || ranks->rank() == 0;
    experiments::RunnerOptions options;
    options.data_dir = f->data;
    options.flights = f->flights;
    options.out_dir = f->out;
    options.model_path = f->model;
    options.subjects = f->subjects;
    options.protocol.segment_s = f->segment_s;
    options.protocol.gap_frames = f->gap_frames;
    options.protocol.folds = f->quick && f->folds_option->count() == 0 ? 1 : f->folds;
    options.seeds = f->seeds.empty() ? std::vector<uint64_t>{f->seed} : f->seeds;
    options.threads = f->threads;
    options.training_progress = f->training_progress;
    options.ranks = ranks.get();
    if (IsInt8Precision(f->precision)) options.precision = Int8RunPrecision();
    experiments::GridOptions grid;
    grid.quick = f->quick;
    grid.segment_s = options.protocol.segment_s;
    if (kind == experiments::ExperimentKind::kSweep) {
      grid.sweep = SweepFromFlags(*f);
    } else {
      grid.epochs = f->quick && f->epochs_option->count() == 0 ? 2 : f->epochs;
    }
    if (kind == experiments::ExperimentKind::kTable1 && !f->no_real_world) {
      options.real_world_model_path =
          !f->real_world_model.empty() ? f->real_world_model : RealFrontnetPath().string();
      grid.real_world_model = !options.real_world_model_path.empty();
      if (!grid.real_world_model && root) {
        std::cerr << "table1: no real-world model in " << (DataDir() / "models").string()
                  << " (give --real-world-model); row A left out\n";
      }
    }
    experiments::RunnerReport report;
    try {
      report = experiments::RunExperiment(experiments::MakeExperiment(kind, grid), options);
    } catch (const std::exception& error) {
      if (ranks == nullptr || ranks->size() == 1) throw;
      // A rank that stops alone would leave the others waiting for it: end them all.
      std::cerr << "error (rank " + std::to_string(ranks->rank()) + "): " + error.what() + "\n";
      ranks->Abort(1);
    }
    if (root) std::cerr << "results: " << report.results_csv << "\n";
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

NANOTUNE_REGISTER_COMMAND("experiment", "Reproduce the paper's tables and figures on the simulated benchmark, "
                          "or sweep hyper-parameters and seeds (also over MPI ranks)",
                          SetupExperiment);

}  // namespace
}  // namespace nanotune::apps
