#include "core/sim/domain.h"

#include <stdexcept>

namespace nanotune::sim {

Domain ParseDomain(const std::string& name) {
  if (name == "sim") return Domain::kSim;
  if (name == "field") return Domain::kField;
  throw std::invalid_argument("unknown domain '" + name + "' (expected 'sim' or 'field')");
}

std::string DomainName(Domain domain) { return domain == Domain::kSim ? "sim" : "field"; }

}  // namespace nanotune::sim
