#pragma once
// The integer model the GAP8 trainer runs: a sequence of stages (conv blocks with
// batch norm and ReLU folded in, max pools, dropout, the final linear layer) with
// int8 weights, int32 master copies, per-channel int32 multipliers and offsets and
// power-of-two activation exponents (docs/quant.md, "Formats"). Each stage records
// which layers of the float ModelSpec it implements, so that the method rules of
// core/nn/finetune_mode.h decide what trains, exactly as on the float path.

#include <cstdint>
#include <string>
#include <vector>

#include "core/nn/model_spec.h"

namespace nanotune::quant {

enum class StageKind : int32_t { kConv = 0, kMaxPool = 1, kDropout = 2, kLinear = 3 };

inline constexpr int kWeightMasterFractionBits = 16;  // W master = q_w * 2^16
inline constexpr int kOutputExponent = -16;            // the final linear writes Q16 poses

struct Stage {
  StageKind kind = StageKind::kConv;
  // Per-sample input and output shapes (channels, height, width). The linear layer
  // sees its input as in_c = C*H*W features of 1 x 1 (PyTorch's flatten order).
  int in_c = 0, in_h = 1, in_w = 1;
  int out_c = 0, out_h = 1, out_w = 1;
  int kernel = 1, stride = 1, padding = 0;  // conv, max pool
  int in_exp = 0;   // activation exponent of the input
  int out_exp = 0;  // of the output (kOutputExponent for the final linear)

  // Conv and linear only.
  int scale_shift = 0;  // S: multiplier m_c means m_c * 2^-S
  int offset_exp = 0;   // e_b: offset b_c means b_c * 2^e_b
  std::vector<int32_t> weight_master;  // [out_c][in_c * kernel * kernel]
  std::vector<int8_t> weight;          // Saturate(RoundShift(master, 16), -127, 127)
  // The int8 weights in the layouts the conv kernels read, derived like `weight` by
  // RefreshWeights (not stored in files), each only for the shapes that read it (a
  // kernel packs a missing one itself):
  // - weight_words: four taps to a little-endian word, [out_c][(taps + 3) / 4], the
  //   last word zero-padded; what a 4-way int8 dot product (GAP8's sdotp4, x86's
  //   vpdpbusd) reads through im2col. Convs that are not DirectConvShape.
  // - channel_words: four input channels of one tap to a word, [out_c][kernel *
  //   kernel][in_c / 4]; the direct VNNI conv's. DirectConvShape convs.
  // - transposed_pairs: output channels 2q and 2q + 1 of one input channel and tap as
  //   an int16 pair, [in_c][kernel * kernel][(out_c + 1) / 2] (an odd out_c's last
  //   pair ends in zero); the direct input gradient's vpdpwssd. DirectTransposedShape.
  std::vector<int32_t> weight_words;
  std::vector<int32_t> channel_words;
  std::vector<int32_t> transposed_pairs;
  std::vector<int32_t> multiplier;     // [out_c]
  std::vector<int32_t> offset;         // [out_c]
  // The float weight scale sigma_c = weight_scale[c] * 2^-weight_scale_shift (one int8
  // step of channel c's unfolded weights): what converts back to float and what the
  // learning rates refer to. Not used by the integer arithmetic itself.
  std::vector<int32_t> weight_scale;
  int weight_scale_shift = 0;

  // Dropout only: the model's drop ratio p as round(p 2^31) (0: no dropout), converted
  // from the float ratio's bits in integer arithmetic (DropRatioQ31).
  int32_t dropout_drop_q31 = 0;

  // The ModelSpec layers this stage implements (-1 where absent).
  int spec_layer = -1;  // the conv / max pool / dropout / linear
  int bn_layer = -1;    // a BatchNorm2d folded into the conv
  int relu_layer = -1;  // a ReLU folded in

  int taps() const { return in_c * kernel * kernel; }
  int64_t in_count() const { return int64_t{in_c} * in_h * in_w; }
  int64_t out_count() const { return int64_t{out_c} * out_h * out_w; }
  int out_pixels() const { return out_h * out_w; }
  bool has_parameters() const { return kind == StageKind::kConv || kind == StageKind::kLinear; }
};

struct IntModel {
  std::string name;
  int in_c = 1, in_h = 0, in_w = 0;  // uint8 pixels, exponent 0
  std::vector<Stage> stages;

  int64_t input_count() const { return int64_t{in_c} * in_h * in_w; }
  int outputs() const { return stages.empty() ? 0 : stages.back().out_c; }
};

// The stage structure of a float model description (shapes, layer indices; no
// parameters or exponents yet): Conv2d [+ BatchNorm2d] + ReLU -> a conv stage,
// MaxPool2d, Dropout, Flatten (free) and a final Linear. Throws
// std::invalid_argument naming the layer the integer path cannot run (a conv not
// followed by ReLU, a Linear that is not the last layer, padding in a max pool).
IntModel StagesFromSpec(const nn::ModelSpec& spec);

// round(p 2^31) for the float32 p whose IEEE bits are `float_bits`, in integer
// arithmetic (the drone reads the ratio as bits; GAP8 has no FPU). Every float in
// [0, 1) has a value below 2^31 (the largest, 1 - 2^-24, gives 2^31 - 2^7). Throws
// std::invalid_argument naming the layer and the bits for a ratio outside [0, 1).
int32_t DropRatioQ31(uint32_t float_bits, const std::string& layer);

// Recomputes every stage's int8 weights from its master copy.
void RefreshWeights(Stage& stage);
// The derived layouts above written to `out`, sized as their Stage members, from the
// stage's int8 weights: RefreshWeights and the kernels that find one missing both
// call these. PackChannelWords needs in_c a multiple of 4; PackTransposedPairs serves
// a linear stage too (its taps are its inputs).
void PackWeightWords(const Stage& stage, int32_t* out);
void PackChannelWords(const Stage& stage, int32_t* out);
void PackTransposedPairs(const Stage& stage, int32_t* out);
// The convs the AVX-512 direct kernels take: in_c a multiple of 4 and stride 1 or 2
// for the forward, stride 1 or 2 for the input gradient (quant/int/kernels_avx512.cc).
bool DirectConvShape(const Stage& stage);
bool DirectTransposedShape(const Stage& stage);
// Whether weight_words is there (RefreshWeights ran on this conv stage's shape).
bool HasWeightWords(const Stage& stage);
// Whether channel_words is there (a conv with in_c a multiple of 4 RefreshWeights saw).
bool HasChannelWords(const Stage& stage);
// Whether transposed_pairs is there (a conv RefreshWeights saw).
bool HasTransposedPairs(const Stage& stage);

// Throws std::invalid_argument naming the stage when shapes, vector sizes or
// exponents are inconsistent (e.g. a corrupt file that passed its checksum).
void CheckIntModel(const IntModel& model);

}  // namespace nanotune::quant
