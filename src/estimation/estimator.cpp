#include "estimation/estimator.hpp"

#include <cmath>

namespace gfimu {

namespace {

template <int N>
class UkfEstimator final : public Estimator {
 public:
  using Filter = Ukf<N>;
  UkfEstimator(const Model& model, const FilterConfig& cfg) : ukf_(model, cfg), cfg_(cfg) {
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
      ukf_.init(y_);
      ukf_.update(y_);
      started_ = true;
      t_init_ = t;
      s.flags |= kFlagReset;
    } else {
      const double dt = t - t_last_;
      if (!(dt > 0.0)) {
        ++health_.time_faults;
        s.flags |= kFlagTimeFault;
      } else if (dt > cfg_.max_gap) {
        ++health_.gaps;
        ukf_.init(y_);
        t_init_ = t;
        s.flags |= kFlagReset;
      } else {
        ukf_.predict(dt);
      }
      ukf_.update(y_);
    }
    if (finite) t_last_ = t;
    const auto& after = ukf_.counters();
    if (after.resets != before.resets) {
      s.flags |= kFlagReset;
      t_init_ = t;
    }
    if (after.cholesky_recoveries != before.cholesky_recoveries) s.flags |= kFlagRepaired;
    health_.resets = after.resets + health_.gaps;
    health_.cholesky_recoveries = after.cholesky_recoveries;
    if (started_ && t - t_init_ < cfg_.settle_time) s.flags |= kFlagInitialising;
    s.x = ukf_.x();
    s.std = ukf_.P().diagonal().cwiseMax(0.0).cwiseSqrt();
    s.nis = ukf_.nis();
    return s;
  }

  const EstimatorHealth& health() const override { return health_; }
  int size() const override { return ukf_.size(); }
  const XMat& covariance() const override { return ukf_.P(); }

 private:
  Filter ukf_;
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
