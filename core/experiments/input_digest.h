#pragma once
// What a run's result depends on besides its settings, as a digest that results.csv
// stores beside the settings: the bytes of the start model and of the flights the run
// reads, and the protocol options that are not columns of their own. Resume matches on
// it, so replacing a model or a flight under the same file name, or changing the
// number of folds (which moves every fold's segment), makes new runs instead of
// reusing stale results.

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace nanotune::experiments {

// SHA-256 of a file's bytes, as 64 hex digits. Throws std::runtime_error naming the
// file when it cannot be read.
std::string FileSha256(const std::string& path);

// SHA-256 of text, as 64 hex digits.
std::string Sha256(std::string_view text);

// The digest of one run's inputs: `parts` (e.g. "model=<sha>", "flight1=<sha>",
// "folds=3") joined, hashed, and cut to its first 16 hex digits (64 bits: a stale
// result is found by accident with probability 2^-64).
std::string InputDigest(const std::vector<std::string>& parts);

}  // namespace nanotune::experiments
