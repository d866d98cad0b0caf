#include "estimation/smoother.hpp"

#include "estimation/ukf_kernels.hpp"

#include <algorithm>
#include <cmath>

namespace gfimu {

namespace {

// 12 x 12 products as coefficient-wise (lazy) products: Eigen sends A * B of this size to
// its blocked GEMM, which costs more than the arithmetic here.
SMat mul(const SMat& a, const SMat& b) { return a.lazyProduct(b); }
SMat mul_t(const SMat& a, const SMat& b) { return a.lazyProduct(b.transpose()); }  // a b^T

// a <- a o b: (u_a + G_a u_b, U_a + G_a U_b G_a^T, G_a G_b).
void compose_right(RtsMap& a, const RtsMap& b) {
  a.u.noalias() += a.G * b.u;
  a.U += mul_t(mul(a.G, b.U), a.G);
  a.G = mul(a.G, b.G);
}

// out = a o b.
void compose(const RtsMap& a, const RtsMap& b, RtsMap& out) {
  out.u.noalias() = a.u + a.G * b.u;
  out.U = a.U + mul_t(mul(a.G, b.U), a.G);
  out.G = mul(a.G, b.G);
}

// (x, P) <- Phi(x, P).
void apply(const RtsMap& m, SVec& x, SMat& P) {
  x = (m.u + m.G * x).eval();
  P = m.U + mul_t(mul(m.G, P), m.G);
}

template <typename V>
SmoothedState published(double t, std::uint64_t seq, const SVec& xf, const V& var_f) {
  SmoothedState s;
  s.t = t;
  s.seq = seq;
  s.x = published_state(xf);
  s.std = published_state(var_f).cwiseMax(0.0).cwiseSqrt();
  return s;
}

}  // namespace

bool rts_map(const SVec& x_filt, const SMat& P_filt, const StepRecord& next, RtsMap& out) {
  if (!next.segment_start) {
    // G = P_f F^T P_p^-1, solved as G^T = P_p^-1 (F P_f) with a Cholesky factor of P_p.
    const SMat FP = mul(next.F, P_filt);
    const Eigen::LLT<SMat> llt(next.P_pred);
    if (llt.info() == Eigen::Success) {
      out.G = llt.solve(FP).transpose();
      out.u.noalias() = x_filt - out.G * next.x_pred;
      out.U = P_filt - mul(out.G, FP);  // P_f - G P_p G^T, since P_p G^T = F P_f
      kernels::symmetrise(out.U);
      if (out.G.allFinite() && out.u.allFinite() && out.U.allFinite()) return true;
    }
  }
  out.u = x_filt;
  out.U = P_filt;
  out.G.setZero();
  return false;
}

// ------------------------------------------------------------------------- RtsSmoother
void RtsSmoother::add(const StepRecord& r) {
  if (has_last_) {
    steps_.push_back(Step{last_.t, last_.seq, RtsMap{}});
    rts_map(last_.x_filt, last_.P_filt, r, steps_.back().map);
  }
  last_ = r;
  has_last_ = true;
}

std::vector<SmoothedState> RtsSmoother::smooth() const {
  std::vector<SmoothedState> out(size());
  if (!has_last_) return out;
  // Backward pass (RTS 1965): from the newest record's filtered state.
  SVec x = last_.x_filt;
  SMat P = last_.P_filt;
  out.back() = published(last_.t, last_.seq, x, SVec(P.diagonal()));
  for (std::size_t k = steps_.size(); k-- > 0;) {
    apply(steps_[k].map, x, P);
    out[k] = published(steps_[k].t, steps_[k].seq, x, SVec(P.diagonal()));
  }
  return out;
}

// -------------------------------------------------------------------- FixedLagSmoother
FixedLagSmoother::FixedLagSmoother(int lag) : FixedLagSmoother(0.0, std::max(lag, 1)) { set_lag(max_lag_); }

FixedLagSmoother::FixedLagSmoother(double seconds, int max_lag) : seconds_(seconds), max_lag_(std::max(max_lag, 1)) {
  const auto blocks = static_cast<std::size_t>((max_lag_ + 1) / 2);
  for (int p = 0; p < 2; ++p) {
    raw_[p].resize(blocks);
    suf_[p].resize(blocks);
  }
  t_.resize(static_cast<std::size_t>(max_lag_) + 1);
  seq_.resize(t_.size());
}

void FixedLagSmoother::set_lag(int lag) {
  lag_ = std::clamp(lag, 1, max_lag_);
  b_ = (lag_ + 1) / 2;  // lag <= 2b: the window spans at most a suffix, a block and a prefix
}

// Map m = count_ - 2 (from record m to m + 1) of the segment. Block beta = m / b, offset o.
void FixedLagSmoother::append(const RtsMap& m) {
  const std::int64_t k = count_ - 2;
  const std::int64_t beta = k / b_;
  const int o = static_cast<int>(k % b_);
  const int p = static_cast<int>(beta & 1);
  raw_[p][static_cast<std::size_t>(o)] = m;
  if (o == 0) {
    pre_ = m;
  } else {
    compose_right(pre_, m);
  }
  if (o == b_ - 1) suf_[p][0] = pre_;  // the whole block
  // One suffix of the previous block per step, from its right end: by offset o, entries
  // b-1-o .. b-1 exist; the window needs entry i >= 1 from offset lag - b - 1 + i on.
  if (beta >= 1 && o <= b_ - 2) {
    const int q = p ^ 1;
    const auto i = static_cast<std::size_t>(b_ - 1 - o);
    if (o == 0) {
      suf_[q][i] = raw_[q][i];
    } else {
      compose(raw_[q][i], suf_[q][i + 1], suf_[q][i]);
    }
  }
}

const RtsMap& FixedLagSmoother::suffix(std::int64_t j) const {
  const std::int64_t beta = j / b_;
  return suf_[beta & 1][static_cast<std::size_t>(j - beta * b_)];
}

std::optional<SmoothedState> FixedLagSmoother::push(const StepRecord& r) {
  const bool linked = count_ > 0 && !r.segment_start;
  if (lag_ == 0 && linked && r.t > t_last_) {
    probe_dt_ += r.t - t_last_;
    if (++probe_n_ == kProbe) set_lag(static_cast<int>(std::lround(seconds_ * kProbe / probe_dt_)));
    count_ = 1;  // the window starts after the probe
  } else if (linked && lag_ > 0 && rts_map(x_last_, P_last_, r, map_)) {
    ++count_;
    append(map_);
  } else {
    count_ = 1;  // r starts a segment
  }
  x_last_ = r.x_filt;
  P_last_ = r.P_filt;
  t_last_ = r.t;
  const auto ring = static_cast<std::int64_t>(t_.size());
  t_[static_cast<std::size_t>((count_ - 1) % ring)] = r.t;
  seq_[static_cast<std::size_t>((count_ - 1) % ring)] = r.seq;
  if (lag_ == 0 || count_ <= lag_) return std::nullopt;

  // The window Phi_j o ... o Phi_m (m = count_ - 2, j = m + 1 - lag) applied to the newest
  // record's filtered state: prefix of block m / b, the whole block before if the window
  // spans three, then the suffix from j (only the diagonal of P at the end).
  const std::int64_t m = count_ - 2, j = m + 1 - lag_;
  const std::int64_t bm = m / b_, bj = j / b_;
  SVec x = x_last_;
  SMat P = P_last_;
  const RtsMap* last = &pre_;
  if (bm != bj) {
    apply(pre_, x, P);
    if (bm - bj == 2) apply(suf_[(bm - 1) & 1][0], x, P);
    last = &suffix(j);
  }
  const SMat GP = mul(last->G, P);
  XVec var;  // the published entries only
  for (int i = 0; i < kXDim; ++i) var(i) = last->U(i, i) + GP.row(i).dot(last->G.row(i));
  x = (last->u + last->G * x).eval();
  const auto at = static_cast<std::size_t>(j % ring);
  return published(t_[at], seq_[at], x, var);
}

}  // namespace gfimu
