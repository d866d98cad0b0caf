// Rauch-Tung-Striebel smoothing of the UKF's estimates (Rauch, Tung & Striebel 1965).
// eq. 4 is linear (under filter.rotating_a, linearised with its Jacobian F), so the
// unscented RTS smoother equals the linear one:
//   G_k   = P_f,k F_{k+1}^T P_p,k+1^-1
//   x_s,k = x_f,k + G_k (x_s,k+1 - x_p,k+1)
//   P_s,k = P_f,k + G_k (P_s,k+1 - P_p,k+1) G_k^T
// Both smoothers hold step k as the affine map Phi_k(x, P) = (u_k + G_k x,
// U_k + G_k P G_k^T) with u_k = x_f,k - G_k x_p,k+1 and U_k = P_f,k - G_k F_{k+1} P_f,k
// (= P_f,k - G_k P_p,k+1 G_k^T), so that (x_s,k, P_s,k) = Phi_k(x_s,k+1, P_s,k+1). The
// last step of a segment has G = 0: nothing is smoothed across a segment start.
//
// Threading: one instance belongs to one thread. Errors: none; RtsSmoother::add allocates
// (it keeps every step), FixedLagSmoother allocates only in its constructor.
#pragma once

#include "estimation/ukf.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <vector>

namespace gfimu {

// The smoother's state: the filter's, [w, a_B, dw, a_lin] (Ukf::x()). A 9-state filter's
// records are padded (pad_state() and friends) with a decoupled a_lin that F keeps and no
// measurement touches, so that smoothing its first nine entries is unchanged.
using SVec = Eigen::Matrix<double, kFMaxDim, 1>;
using SMat = Eigen::Matrix<double, kFMaxDim, kFMaxDim>;
template <typename V>
SVec pad_state(const V& x) {
  if constexpr (V::RowsAtCompileTime == kFMaxDim) {
    return x;  // a 12-state filter's record needs no padding
  } else {
    SVec s = SVec::Zero();
    s.template head<V::RowsAtCompileTime>() = x;
    return s;
  }
}
template <typename M>
SMat pad_matrix(const M& m) {  // covariance (unit variance on the padding) or F (identity)
  if constexpr (M::RowsAtCompileTime == kFMaxDim) {
    return m;
  } else {
    SMat s = SMat::Identity();
    s.template topLeftCorner<M::RowsAtCompileTime, M::RowsAtCompileTime>() = m;
    return s;
  }
}

// One filter step as the smoother needs it, in the filter's order (SVec).
struct StepRecord {
  double t = 0.0;
  std::uint64_t seq = 0;
  // No link to the previous record: the first sample, a reset or re-initialisation, a
  // switch of the published sign hypothesis, or a time fault (no prediction was made).
  bool segment_start = true;
  SVec x_pred = SVec::Zero();  // after predict, before update (eq. 4)
  SMat P_pred = SMat::Identity();
  SVec x_filt = SVec::Zero();  // after update: what the State published
  SMat P_filt = SMat::Identity();
  SMat F = SMat::Identity();  // transition of this step's predict (x_pred ~ F x_filt,prev)
};

// A smoothed state in the published order [a_B, w, dw], as State::x and State::std.
struct SmoothedState {
  double t = 0.0;
  std::uint64_t seq = 0;
  XVec x = XVec::Zero();
  XVec std = XVec::Zero();  // square roots of diag P_s
};

// Phi_k of the header comment.
struct RtsMap {
  SVec u = SVec::Zero();
  SMat U = SMat::Zero();
  SMat G = SMat::Zero();
};

// Phi_k from record k's filtered state and record k+1. False (and the map of a segment's
// last step, G = 0) when next starts a segment or P_p,k+1 is not positive definite.
bool rts_map(const SVec& x_filt, const SMat& P_filt, const StepRecord& next, RtsMap& out);

// The fixed-interval smoother: keeps every step (about 2.4 KB each), one backward pass.
class RtsSmoother {
 public:
  void add(const StepRecord& r);
  std::size_t size() const { return steps_.size() + (has_last_ ? 1 : 0); }
  // The smoothed states of all records so far, in order.
  std::vector<SmoothedState> smooth() const;

 private:
  struct Step {
    double t;
    std::uint64_t seq;
    RtsMap map;
  };
  std::deque<Step> steps_;  // every record but the last, with its map (no reallocation)
  bool has_last_ = false;
  StepRecord last_;
};

// The fixed-lag smoother for the daemon: after each record, the smoothed state of the
// sample `lag` records back, given everything up to the newest, which equals
// RtsSmoother::smooth() over the records so far at that sample. Nothing until lag + 1
// records of one segment have arrived.
//
// The window's maps Phi_j .. Phi_n-1 are composed by blocks of b = ceil(lag / 2) steps
// (running prefix of the newest block, whole previous block, suffixes of the block before,
// built one per step from its right end), so that a step costs about a dozen 12x12 products
// whatever the lag; the suffixes of a block are complete before the window needs them.
class FixedLagSmoother {
 public:
  // A lag of `lag` >= 1 records.
  explicit FixedLagSmoother(int lag);
  // A lag of `seconds`, converted to records from the mean of the first kProbe intervals
  // between linked records (round(seconds / dt), 1..max_lag); storage for max_lag is
  // allocated here.
  FixedLagSmoother(double seconds, int max_lag);

  // Storage for a lag of `seconds` at sample rates up to kMaxRate.
  static constexpr double kMaxRate = 4000.0;  // Hz (the ADXL355's highest data rate)
  static int max_lag_for(double seconds) { return std::max(1, static_cast<int>(std::ceil(seconds * kMaxRate))); }

  std::optional<SmoothedState> push(const StepRecord& r);
  int lag() const { return lag_; }  // 0 until known
  int max_lag() const { return max_lag_; }

 private:
  void set_lag(int lag);
  const RtsMap& suffix(std::int64_t j) const;
  void append(const RtsMap& m);

  double seconds_ = 0.0;
  int max_lag_ = 0;
  int lag_ = 0;
  int b_ = 0;  // block size
  // The newest record (filtered) and the count of records of its segment.
  SVec x_last_ = SVec::Zero();
  SMat P_last_ = SMat::Identity();
  double t_last_ = 0.0;
  std::int64_t count_ = 0;
  static constexpr int kProbe = 8;
  int probe_n_ = 0;
  double probe_dt_ = 0.0;
  std::vector<double> t_;  // t and seq of the last max_lag + 1 records
  std::vector<std::uint64_t> seq_;
  // Maps of the current and previous blocks (by block parity), suffix compositions
  // Phi_i o ... o Phi_end of the previous two blocks (entry 0: the whole block), and the
  // running prefix of the current block.
  std::vector<RtsMap> raw_[2];
  std::vector<RtsMap> suf_[2];
  RtsMap pre_;
  RtsMap map_;  // scratch
};

}  // namespace gfimu
