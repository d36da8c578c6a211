#pragma once
// The two domains of the simulated world: `sim`, the clean pretraining world (like
// a game-engine simulator), and `field`, the deployment world (other rooms,
// lighting, clutter and people, and the real camera's imperfections).

#include <string>

namespace nanotune::sim {

enum class Domain { kSim, kField };

// "sim" or "field"; throws std::invalid_argument naming any other value.
Domain ParseDomain(const std::string& name);
std::string DomainName(Domain domain);

}  // namespace nanotune::sim
