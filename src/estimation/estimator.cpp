#include "estimation/estimator.hpp"

#include <cmath>

namespace gfimu {

namespace {

template <int N>
class UkfEstimator final : public Estimator {
 public:
  using Filter = Ukf<N>;
  UkfEstimator(const Model& model, const FilterConfig& cfg) : ukf_(model, cfg), alt_(model, cfg), cfg_(cfg) {
    y_ = Filter::YVec::Zero(model.size());
  }

  State step(double t, std::span<const double> y) override {
    State s;
    s.t = t;
    s.seq = health_.samples++;
    bool finite = y.size() == static_cast<size_t>(ukf_.size()) && std::isfinite(t);
    for (size_t i = 0; finite && i < y.size(); ++i) {
      finite = std::isfinite(y[i]);
      y_(static_cast<Eigen::Index>(i)) = y[i];
    }
    const auto before = ukf_.counters();
    if (!finite) {
      ++health_.invalid_samples;
      s.flags |= kFlagInvalid | (started_ ? 0u : kFlagInitialising);
    } else if (!started_) {
      start(t);
      started_ = true;
      s.flags |= kFlagReset;
    } else {
      const double dt = t - t_last_;
      if (!(dt > 0.0)) {
        ++health_.time_faults;
        s.flags |= kFlagTimeFault;
      } else if (dt > cfg_.max_gap) {
        ++health_.gaps;
        start(t);
        s.flags |= kFlagReset;
      } else {
        ukf_.predict(dt);
        if (resolving_) alt_.predict(dt);
      }
    }
    if (finite) {
      t_last_ = t;
      ukf_.update(y_);
      if (ukf_.counters().resets != before.resets) {
        start(t);  // the filter re-initialised itself: resolve the sign again
        ukf_.update(y_);
        s.flags |= kFlagReset;
      }
      if (resolving_) resolve(t);
    }
    const auto& after = ukf_.counters();
    if (after.cholesky_recoveries != before.cholesky_recoveries) s.flags |= kFlagRepaired;
    health_.resets = after.resets + health_.gaps;
    health_.cholesky_recoveries = after.cholesky_recoveries + alt_.counters().cholesky_recoveries;
    if (started_ && t - t_init_ < cfg_.settle_time) s.flags |= kFlagInitialising;
    const Filter& out = (resolving_ && nis_alt_ < nis_main_) ? alt_ : ukf_;
    s.x = to_published(out.x());
    s.std = to_published(XVec(out.P().diagonal())).cwiseMax(0.0).cwiseSqrt();
    s.nis = out.nis();
    return s;
  }

  const EstimatorHealth& health() const override { return health_; }
  int size() const override { return ukf_.size(); }
  XMat covariance() const override { return to_published(ukf_.P()); }

 private:
  // (Re)initialise from eq. 3 with two hypotheses, w and -w, which the quadratic terms
  // cannot tell apart; both run until settle_time has passed and the one whose innovations
  // fit better (lower summed NIS) is kept. Only the evolution under eq. 4 with the measured
  // dw separates them, so with dw = 0 the choice stays arbitrary, as it physically is.
  void start(double t) {
    ukf_.init(y_);
    alt_.adopt(ukf_);
    alt_.mirror_w();
    resolving_ = true;
    nis_main_ = nis_alt_ = 0.0;
    t_init_ = t;
  }
  void resolve(double t) {
    alt_.update(y_);
    nis_main_ += ukf_.nis();
    nis_alt_ += alt_.nis();
    if (t - t_init_ >= cfg_.settle_time) {
      if (nis_alt_ < nis_main_) ukf_.adopt(alt_);
      resolving_ = false;
    }
  }

  Filter ukf_;
  Filter alt_;
  bool resolving_ = false;
  double nis_main_ = 0.0, nis_alt_ = 0.0;
  FilterConfig cfg_;
  typename Filter::YVec y_;
  EstimatorHealth health_;
  bool started_ = false;
  double t_last_ = 0.0;
  double t_init_ = 0.0;
};

}  // namespace

std::unique_ptr<Estimator> make_estimator(const Model& model, const FilterConfig& cfg) {
  if (model.size() == 12) return std::make_unique<UkfEstimator<12>>(model, cfg);
  return std::make_unique<UkfEstimator<Eigen::Dynamic>>(model, cfg);
}

}  // namespace gfimu
