#pragma once
// The integer model file (".ntq"): what a GAP8 deployment loads, and what
// `finetune --precision int8` can write. Little-endian, versioned, CRC-32 checked;
// the layout is in docs/quant.md ("Model file").

#include <string>

#include "quant/int/int_model.h"

namespace nanotune::quant {

inline constexpr char kIntModelMagic[4] = {'N', 'T', 'Q', 'M'};
// Version 2 added the dropout ratio; version 1 files are still read (ratio 1/2).
inline constexpr uint32_t kIntModelFileVersion = 2;

// Serialises and writes through core/util/atomic_file.h.
std::string SerializeIntModel(const IntModel& model);
void SaveIntModel(const IntModel& model, const std::string& path, bool overwrite);

// Throws std::runtime_error naming the file and the field for a truncated or corrupt
// file (bad magic, unknown version, impossible sizes, checksum mismatch, shapes that
// do not chain).
IntModel ParseIntModel(const std::string& bytes, const std::string& path);
IntModel LoadIntModel(const std::string& path);

}  // namespace nanotune::quant
