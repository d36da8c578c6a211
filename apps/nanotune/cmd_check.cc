// `nanotune check`: the candidate check (core/train/candidate_check.h) for any two
// models on a flight log that neither trained on: would the daemon (or `finetune`)
// offer the candidate in place of the current model?
#include <cstdio>
#include <iostream>
#include <numeric>

#include "apps/nanotune/candidate_report.h"
#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/nn/onnx_io.h"

namespace nanotune::apps {
namespace {

CommandRunner SetupCheck(CLI::App& app) {
  struct Options {
    std::string current, candidate, flight;
    double holdback = 1.0;
    double dt = 2.0;
    uint64_t seed = 0;
    int threads = 2;
    bool json = false;
  };
  auto opt = std::make_shared<Options>();
  app.add_option("--current", opt->current, "The live (or base) ONNX model")->required()->check(CLI::ExistingFile);
  app.add_option("--candidate", opt->candidate, "The fine-tuned ONNX model")->required()->check(CLI::ExistingFile);
  app.add_option("--flight", opt->flight, "Flight log neither model trained on (or a collection, with --holdback)")
      ->required()->check(CLI::ExistingFile);
  app.add_option("--holdback", opt->holdback,
                 "Check on the last FRACTION of the log's frames (1: all; 0.25: what `finetune` and the daemon "
                 "hold back of a collection)")
      ->capture_default_str()->check(RealIn(0, 1, /*lo_excluded=*/true));
  app.add_option("--dt", opt->dt, "State-consistency dt of the pairs when the log has no labels (shorter ones are "
                                  "tried when none fits)")
      ->capture_default_str()->check(PositiveAtMost(3600));
  AddSeedOption(app, opt->seed, "Seed of the bootstrap");
  AddThreadsOption(app, opt->threads);
  app.add_flag("--json", opt->json, "Print the evidence as JSON");
  return [opt]() {
    const data::Flight flight = LoadFlight(opt->flight);
    std::vector<int> frames(flight.samples.size());
    std::iota(frames.begin(), frames.end(), 0);
    if (opt->holdback < 1.0) frames = train::SplitHoldBack(frames, opt->holdback).held_back;
    train::CandidateCheckOptions options;
    options.dt_s = opt->dt;
    options.min_dt_s = std::min(options.min_dt_s, opt->dt);
    options.seed = opt->seed;
    options.threads = opt->threads;
    const train::CandidateCheck check =
        train::CheckCandidate(nn::ImportOnnx(opt->current), nn::ImportOnnx(opt->candidate), flight, frames, options);
    if (opt->json) {
      nlohmann::json out = train::ToJson(check);
      out["current_model"] = opt->current;
      out["candidate_model"] = opt->candidate;
      out["flight"] = opt->flight;
      std::cout << DumpJson(out) << std::endl;
    } else {
      PrintCandidateCheck(check);
    }
    return check.passed ? 0 : kCandidateRefusedExit;
  };
}

NANOTUNE_REGISTER_COMMAND("check", "Would a fine-tuned candidate be offered? Its evidence against the current model "
                                   "on a flight",
                          SetupCheck);

}  // namespace
}  // namespace nanotune::apps
