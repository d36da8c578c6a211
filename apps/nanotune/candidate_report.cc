#include "apps/nanotune/candidate_report.h"

#include <cstdio>

#include "core/data/metrics.h"

namespace nanotune::apps {

void PrintCandidateCheck(const train::CandidateCheck& check, const std::string& indent) {
  std::printf("%scheck: %s\n", indent.c_str(), check.message.c_str());
  if (check.evidence == train::CheckEvidence::kNone) return;
  const char* what = check.evidence == train::CheckEvidence::kLabels ? "MAE" : "residual";
  std::printf("%s  %-6s %10s %10s %10s %22s\n", indent.c_str(), "", (std::string("current ") + what).c_str(),
              "candidate", "drop", "bounds of the drop");
  const auto row = [&](const char* name, const train::CheckEffect& e) {
    std::printf("%s  %-6s %10.4f %10.4f %+10.4f   [%+8.4f, %+8.4f]\n", indent.c_str(), name, e.current, e.candidate,
                e.drop.mean, e.drop.lower, e.drop.upper);
  };
  row("mean", check.mean);
  for (int k = 0; k < 4; ++k) row(data::kOutputNames[k], check.outputs[k]);
}

}  // namespace nanotune::apps
