#include "quant/int/losses.h"

#include "quant/int/fixed_point.h"
#include "quant/int/trig.h"

namespace nanotune::quant {
namespace {

int Sign(int64_t v) { return (v > 0) - (v < 0); }

// (c x - s y, s x + c y) with Q30 c, s and Q16 x, y -> Q16.
std::array<int64_t, 2> Rotate(const SinCos& r, int64_t x, int64_t y) {
  return {RoundShift<int64_t>(r.cos * x - int64_t{r.sin} * y, 30),
          RoundShift<int64_t>(r.sin * x + int64_t{r.cos} * y, 30)};
}

}  // namespace

PairResidualQ StateConsistencyResidualQ(const PoseQ16& p_i, const PoseQ16& p_j, const PoseQ16& odo,
                                        const PoseQ16& subject) {
  // Q = odo * p_j; composed = p_i^-1 * Q = (R(-phi_i) (Q.t - p_i.t), Q.phi - phi_i).
  const SinCos ro = SinCosQ16(odo[3]);
  const std::array<int64_t, 2> t = Rotate(ro, p_j[0], p_j[1]);
  const int64_t qx = odo[0] + t[0], qy = odo[1] + t[1], qz = int64_t{odo[2]} + p_j[2];
  const int64_t dx = qx - p_i[0], dy = qy - p_i[1];
  const SinCos ri = SinCosQ16(p_i[3]);
  const SinCos minus_i{-ri.sin, ri.cos};
  const std::array<int64_t, 2> r = Rotate(minus_i, dx, dy);
  const int64_t rz = qz - p_i[2];
  const int64_t rphi = int64_t{odo[3]} + p_j[3] - p_i[3];

  PairResidualQ out;
  out.residual = {static_cast<int32_t>(r[0] - subject[0]), static_cast<int32_t>(r[1] - subject[1]),
                  static_cast<int32_t>(rz - subject[2]), WrapAngleQ16(rphi - subject[3])};
  // d r / d p_i: translation -R(-phi_i); d (rx, ry) / d phi_i = (ry, -rx) (Q16 -> Q30).
  const int32_t c = ri.cos, s = ri.sin;
  out.jacobian_i = {-c, -s, 0, r[1] << 14,  //
                    s,  -c, 0, -(r[0] << 14),
                    0,  0,  -kOneQ30, 0,  //
                    0,  0,  0, -kOneQ30};
  // d r / d p_j: translation R(phi_o - phi_i).
  const SinCos rd = SinCosQ16(WrapAngleQ16(int64_t{odo[3]} - p_i[3]));
  out.jacobian_j = {rd.cos, -rd.sin, 0, 0,  //
                    rd.sin, rd.cos,  0, 0,  //
                    0,      0,       kOneQ30, 0,  //
                    0,      0,       0, kOneQ30};
  return out;
}

PoseQ16 CarriedTargetQ(const PoseQ16& start, const PoseQ16& source, const PoseQ16& target) {
  PoseQ16 out;
  for (int k = 0; k < 3; ++k) {
    out[k] = static_cast<int32_t>(Saturate<int64_t>(int64_t{start[k]} + (int64_t{target[k]} - source[k]), INT32_MIN,
                                                    INT32_MAX));
  }
  out[3] = WrapAngleQ16(int64_t{start[3]} + WrapAngleQ16(int64_t{target[3]} - source[3]));
  return out;
}

void AddTaskLoss(std::span<const int32_t> predictions, std::span<const TaskTargetQ> targets, int64_t weight_q30,
                 std::span<int64_t> grad, LossAccumulator* loss) {
  for (const TaskTargetQ& t : targets) {
    for (int k = 0; k < 4; ++k) {
      const int64_t p = predictions[t.row * 4 + k];
      const int64_t r = k == 3 ? WrapAngleQ16(p - t.target[k]) : p - t.target[k];
      loss->task_l1_sum_q16 += r < 0 ? -r : r;
      grad[t.row * 4 + k] += Sign(r) * RoundShift<int64_t>(weight_q30, -10);
    }
  }
}

void AddStateConsistencyLoss(std::span<const int32_t> predictions, std::span<const PairQ> pairs,
                             int64_t weight_q30, std::span<int64_t> grad, LossAccumulator* loss) {
  for (const PairQ& pair : pairs) {
    const auto pose = [&](int row) {
      return PoseQ16{predictions[row * 4], predictions[row * 4 + 1], predictions[row * 4 + 2],
                     predictions[row * 4 + 3]};
    };
    const PairResidualQ r =
        StateConsistencyResidualQ(pose(pair.i), pose(pair.j), pair.odometry_ij, pair.subject_motion_ij);
    for (int row = 0; row < 4; ++row) {
      const int64_t v = r.residual[row];
      loss->sc_l1_sum_q16 += v < 0 ? -v : v;
      const int sign = Sign(v);
      if (sign == 0) continue;
      // J^T sign(r): column k of the Jacobians, Q30 weight x Q30 entry.
      for (int k = 0; k < 4; ++k) {
        grad[pair.i * 4 + k] += static_cast<int64_t>(RoundShift<int128>(int128{sign * weight_q30} * r.jacobian_i[row * 4 + k], 20));
        grad[pair.j * 4 + k] += static_cast<int64_t>(RoundShift<int128>(int128{sign * weight_q30} * r.jacobian_j[row * 4 + k], 20));
      }
    }
  }
}

}  // namespace nanotune::quant
