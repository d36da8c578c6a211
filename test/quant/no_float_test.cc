// The integer path must contain no floating point: disassemble every object of
// nanotune_quant_int and fail on x87, scalar or packed float arithmetic, float
// compares and conversions to or from float, and on calls into libm or soft-float.
// Integer SIMD (vpmaddubsw, vpdpbusd, ...) and register moves/shuffles are fine.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <memory>
#include <regex>
#include <sstream>
#include <string>

namespace {

std::string RunCommand(const std::string& command) {
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(popen(command.c_str(), "r"), pclose);
  if (!pipe) return {};
  std::string out;
  std::array<char, 65536> buffer;
  size_t n;
  while ((n = fread(buffer.data(), 1, buffer.size(), pipe.get())) > 0) out.append(buffer.data(), n);
  return out;
}

// The mnemonic of one `objdump -d --no-show-raw-insn` line, or "".
std::string Mnemonic(const std::string& line) {
  static const std::regex instruction(R"(^\s+[0-9a-f]+:\s+(\{[a-z0-9]+\}\s+)?([a-z0-9]+))");
  std::smatch m;
  return std::regex_search(line, m, instruction) ? m[2].str() : std::string();
}

bool IsFloatInstruction(const std::string& op) {
  static const std::regex x87(
      R"(^f(ld|st|ild|ist|isttp|add|sub|mul|div|chs|abs|sqrt|xch|com|ucom|rndint|sin|cos|sincos|patan|ptan|prem|scale|xtract|2xm1|yl2x|ninit|init|ldcw|nstcw|stcw|cmov|free|ld1|ldz|ldpi|ldl2e|ldln2)[a-z0-9]*$)");
  static const std::regex sse_arith(
      R"(^v?(add|sub|mul|div|sqrt|min|max|rcp|rsqrt|rcp14|rsqrt14|hadd|hsub|addsub|dp|round|rndscale|getexp|getmant|scalef|range|reduce|fixupimm|cmp[a-z]*)(ss|sd|ps|pd|sh|ph)$)");
  static const std::regex fma(R"(^v?f(n)?m(add|sub|addsub|subadd)[0-9]*(ss|sd|ps|pd|sh|ph)$)");
  static const std::regex compare(R"(^v?u?comis[sd]$)");
  static const std::regex scalar_move(R"(^v?movs[sd]$)");  // AT&T string moves are movsb/w/l/q
  return std::regex_match(op, x87) || std::regex_match(op, sse_arith) || std::regex_match(op, fma) ||
         std::regex_match(op, compare) || std::regex_match(op, scalar_move) ||
         op.find("cvt") != std::string::npos;
}

TEST(NoFloat, ClassifierSeesFloatAndIntegerInstructions) {
  for (const char* op : {"addss", "vfmadd231ps", "cvtsi2sd", "vcvttss2si", "fldl", "faddp", "vmulpd", "comisd",
                         "vmovss", "vsqrtsd", "vmaxps", "vcmpltps", "fistpl"}) {
    EXPECT_TRUE(IsFloatInstruction(op)) << op;
  }
  for (const char* op : {"vpdpbusd", "vpmaddubsw", "vpmaddwd", "vpaddd", "imul", "vmovdqu8", "vxorps", "vshufps",
                         "movsbl", "movslq", "vpbroadcastd", "lfence", "vmovaps", "movsl"}) {
    EXPECT_FALSE(IsFloatInstruction(op)) << op;
  }
  EXPECT_EQ(Mnemonic("  4005d6:\tvfmadd231ps %zmm1,%zmm2,%zmm3"), "vfmadd231ps");
  EXPECT_EQ(Mnemonic("  12:\t{vex} vpdpbusd %ymm1,%ymm2,%ymm3"), "vpdpbusd");
}

TEST(NoFloat, IntegerLibraryHasNoFloatingPointInstructions) {
  const std::string archive = NANOTUNE_QUANT_INT_ARCHIVE;
  const std::string disassembly = RunCommand(std::string(NANOTUNE_OBJDUMP) + " -d --no-show-raw-insn '" + archive + "'");
  ASSERT_NE(disassembly.find("file format"), std::string::npos) << "could not disassemble " << archive;
  std::istringstream lines(disassembly);
  std::string line, function;
  int instructions = 0, offending = 0;
  std::string report;
  while (std::getline(lines, line)) {
    if (!line.empty() && line.back() == ':' && line.find('<') != std::string::npos) function = line;
    const std::string op = Mnemonic(line);
    if (op.empty()) continue;
    ++instructions;
    if (IsFloatInstruction(op) && ++offending <= 20) report += function + "\n    " + line + "\n";
  }
  EXPECT_GT(instructions, 1000);  // the library really was read
  EXPECT_EQ(offending, 0) << report;
}

// A level's unit (kernels_avx2.cc, kernels_avx512.cc) must define only its own
// functions: an inline or template copy it shared with baseline code could be what the
// linker keeps, and run AVX-512 instructions on a CPU without them.
TEST(NoFloat, LevelUnitsDefineOnlyTheirOwnFunctions) {
  const std::string symbols = RunCommand(std::string(NANOTUNE_NM) + " -g --defined-only -C '" +
                                         NANOTUNE_QUANT_INT_ARCHIVE + "'");
  std::istringstream lines(symbols);
  std::string line, member, report;
  int units = 0, defined = 0;
  while (std::getline(lines, line)) {
    if (line.size() > 5 && line.substr(line.size() - 3) == ".o:") {
      member = line.substr(0, line.size() - 1);
      units += member == "kernels_avx2.cc.o" || member == "kernels_avx512.cc.o";
      continue;
    }
    const std::string level = member == "kernels_avx2.cc.o" ? "Avx2(" : member == "kernels_avx512.cc.o" ? "Avx512(" : "";
    if (level.empty() || line.empty()) continue;
    ++defined;
    const bool own = line.find("nanotune::quant::") != std::string::npos &&
                     (line.find(level) != std::string::npos || line.find("Vnni(") != std::string::npos);
    if (!own && line.find("DW.ref.__gxx_personality_v0") == std::string::npos) report += member + ": " + line + "\n";
  }
  EXPECT_EQ(units, 2) << symbols;
  EXPECT_GE(defined, 9);  // four kernels per level and the VNNI forward
  EXPECT_TRUE(report.empty()) << report;
}

TEST(NoFloat, IntegerLibraryCallsNoMathOrSoftFloat) {
  const std::string undefined = RunCommand(std::string(NANOTUNE_NM) + " -u -C '" + NANOTUNE_QUANT_INT_ARCHIVE + "'");
  static const std::regex math(
      R"(\b(sqrtf?|sinf?|cosf?|tanf?|atan2?f?|expf?|exp2f?|logf?|log2f?|powf?|floorf?|ceilf?|l?l?roundf?|truncf?|fmodf?|hypotf?|ldexpf?|frexpf?|sincosf?|__[a-z]+[sdt]f[0-9]?)\b)");
  std::istringstream lines(undefined);
  std::string line, report;
  while (std::getline(lines, line)) {
    if (std::regex_search(line, math)) report += line + "\n";
  }
  EXPECT_TRUE(report.empty()) << report;
}

}  // namespace
