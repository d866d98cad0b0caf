#include "estimation/estimator.hpp"

#include "estimation/aligner.hpp"
#include "estimation/orientation.hpp"
#include "estimation/still_detector.hpp"

#include <array>
#include <cmath>
#include <vector>

namespace gfimu {

namespace {

// What follows from each state alone, in sample order: the sign confidence, the low-rate
// flag and the orientation integrated from w (orientation.hpp).
class StateAnnotator {
 public:
  explicit StateAnnotator(const FilterConfig& cfg)
      : sign_std_scale_(cfg.sign_std_scale), observability_rate_(cfg.observability_rate) {}
  void annotate(State& s) {
    s.sign_conf = sign_confidence(s.x, s.std, sign_std_scale_);
    if (s.x.segment<3>(kXW).norm() < observability_rate_) s.flags |= kFlagLowRate;
    // Orientation: levelled on the first valid sample, then integrated over each predicted
    // one (heading kept across filter re-initialisations).
    const bool finite = (s.flags & kFlagInvalid) == 0;
    if (finite && !started_) {
      orient_.reset(s.x.segment<3>(kXA));
      started_ = true;
    } else if (finite && s.dt > 0.0) {
      orient_.update(s.dt, s.x.segment<3>(kXW), s.std.segment<3>(kXW), s.x.segment<3>(kXA));
    }
    const Eigen::Quaterniond& q = orient_.q();
    s.q = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
    s.yaw_std = orient_.yaw_std();
  }

 private:
  double sign_std_scale_, observability_rate_;
  Orientation orient_;
  bool started_ = false;
};

template <int N, int D>
class UkfEstimator final : public Estimator {
 public:
  using Filter = Ukf<N, D>;
  UkfEstimator(const Model& model, const FilterConfig& cfg, const HealthConfig& hc)
      : ukf_(model, cfg),
        alt_(model, cfg),
        annotator_(cfg),
        cfg_(cfg),
        sensors_(model.size(), hc),
        nis_(hc),
        aligner_(delays(model), cfg.max_gap, hc.max_abs),
        still_(model, cfg),
        offsets_(model, cfg.offset_walk),
        offset_limit_(hc.offset_limit) {
    y_ = Filter::YVec::Zero(model.size());
    n_ = model.size();
    cal_offset_ = model.offset();
    e_ = StillDetector::Vec::Zero(n_);
    if (n_ > kZDim) {
      // Hat matrix of the weighted least squares of eq. 3 (H = A A^+), for excluding a
      // faulty sensor: with y_S replaced by the fit of the others, eq. 3 and the UKF's
      // z-space update see only the others (docs/filter.md, "Sensor health").
      hat_ = model.A() * model.pinv();
      offset_ = model.offset();
    }
  }

  using Estimator::step;
  State step(double t, std::span<const double> y, std::span<const double> offset) override {
    if (cfg_.align && y.size() == static_cast<size_t>(n_)) {
      // Every value at one instant (aligner.hpp); from here on t is that instant.
      const std::span<double> out(aligned_.data(), y.size());
      if (aligner_.align(t, y, offset, out) > 0) ++health_.align_clamped;
      y = out;
      t += aligner_.reference_delay();
    }
    State s;
    s.t = t;
    s.seq = health_.samples++;
    bool finite = y.size() == static_cast<size_t>(ukf_.size()) && std::isfinite(t);
    for (size_t i = 0; finite && i < y.size(); ++i) {
      finite = std::isfinite(y[i]);
      y_(static_cast<Eigen::Index>(i)) = y[i];
    }
    if (finite && !sensors_.in_range(y)) {
      finite = false;
      ++health_.out_of_range;
    }
    bool still = false;
    if (finite) {
      if (sensors_.observe(y)) update_exclusion();
      if (sensors_.faulty_mask()) s.flags |= kFlagSensorFault;
      if (cfg_.zero_rate || cfg_.offset_tracking) still = track_still(t);
      if (still) s.flags |= kFlagStill;
      if (excluded_k_) exclude();
    }
    const auto before = ukf_.counters();
    double step_dt = 0.0;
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
        step_dt = dt;
        if (recording_) capture_prediction();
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
      if (resolving_) {
        resolve(t);
        nis_.clear();
      } else if (nis_.add(ukf_.nis())) {
        // Innovations inconsistent with P over a whole window: the filter diverged.
        // Start again from the direct solution (eq. 3) of this sample.
        ++health_.divergences;
        const Vec3 w_before = ukf_.x().template segment<3>(kFW);
        start(t);
        if (cfg_.keep_sign) keep_sign(w_before);
        ukf_.update(y_);
        resolve(t);
        s.flags |= kFlagReset | kFlagDiverged;
      }
    }
    if (still && cfg_.zero_rate && started_ && (s.flags & kFlagReset) == 0) {
      // The detector says w = dw = 0 (docs/filter.md, "Still periods").
      const double vw = cfg_.zero_rate_std_w * cfg_.zero_rate_std_w;
      const double vdw = cfg_.zero_rate_std_dw * cfg_.zero_rate_std_dw;
      ukf_.zero_rate_update(vw, vdw);
      if (resolving_) alt_.zero_rate_update(vw, vdw);
    }
    const auto& after = ukf_.counters();
    if (after.cholesky_recoveries != before.cholesky_recoveries) s.flags |= kFlagRepaired;
    health_.resets = after.resets + health_.gaps + health_.divergences;
    health_.sensor_faults = sensors_.stuck_events() + sensors_.clip_events();
    health_.sensor_recoveries = sensors_.recoveries();
    health_.faulty_mask = sensors_.faulty_mask() | health_.offset_fault_mask;
    if (health_.offset_fault_mask) s.flags |= kFlagSensorFault;
    health_.cholesky_recoveries = after.cholesky_recoveries + alt_.counters().cholesky_recoveries;
    if (started_ && t - t_init_ < cfg_.settle_time) s.flags |= kFlagInitialising;
    const Filter& out = (resolving_ && nis_alt_ + main_bias_ < nis_main_) ? alt_ : ukf_;
    if (recording_) finish_record(s, out, &out == &alt_ ? hyp_alt_ : hyp_main_, finite, step_dt > 0.0);
    s.x = published_state(out.x());
    s.std = published_state(out.P().diagonal()).cwiseMax(0.0).cwiseSqrt();
    s.nis = out.nis();
    s.dt = step_dt;
    annotator_.annotate(s);
    return s;
  }

  const EstimatorHealth& health() const override { return health_; }
  int size() const override { return ukf_.size(); }
  void set_recording(bool on) override {
    recording_ = on;
    last_hyp_ = ~std::uint64_t{0};  // the next record starts a segment
  }
  const StepRecord& record() const override { return rec_; }

 private:
  // (Re)initialise from eq. 3 with two hypotheses, w and -w, which the quadratic terms
  // cannot tell apart; both run until settle_time has passed and the one whose innovations
  // fit better (lower summed NIS) is kept. Only the evolution under eq. 4 with the measured
  // dw separates them, so with dw = 0 the choice stays arbitrary, as it physically is.
  void start(double t) {
    ukf_.init(y_);
    alt_.adopt(ukf_);
    alt_.mirror_w();
    hyp_main_ = ++hyp_count_;
    hyp_alt_ = ++hyp_count_;
    resolving_ = true;
    nis_main_ = nis_alt_ = 0.0;
    main_bias_ = 0.0;
    t_init_ = t;
  }
  // filter.keep_sign: a divergence re-initialisation keeps the sign the filter had. The
  // divergence test fires on model mismatch too (a violent flick), where w was mostly
  // right; starting both hypotheses afresh there published -w for a few samples. The
  // mirrored hypothesis still wins if its innovations fit better by sign_margin.
  void keep_sign(const Vec3& w_before) {
    if (ukf_.x().template segment<3>(kFW).dot(w_before) < 0.0) {
      ukf_.mirror_w();
      alt_.mirror_w();
    }
    main_bias_ = cfg_.sign_margin;
  }
  void resolve(double t) {
    alt_.update(y_);
    nis_main_ += ukf_.nis();
    nis_alt_ += alt_.nis();
    if (t - t_init_ >= cfg_.settle_time) {
      if (nis_alt_ + main_bias_ < nis_main_) {
        ukf_.adopt(alt_);
        hyp_main_ = hyp_alt_;
      }
      resolving_ = false;
    }
  }

  // The smoother's record. Each (re)start numbers its two hypotheses; a record links to
  // the previous one only if the same hypothesis was published and predicted from it.
  void capture_prediction() {
    rec_.x_pred = pad_state(ukf_.x());
    rec_.P_pred = pad_matrix(ukf_.P());
    rec_.F = pad_matrix(ukf_.last_F());
    pred_hyp_main_ = hyp_main_;
    pred_hyp_alt_ = 0;
    if (resolving_) {
      alt_x_pred_ = pad_state(alt_.x());
      alt_P_pred_ = pad_matrix(alt_.P());
      alt_F_ = pad_matrix(alt_.last_F());
      pred_hyp_alt_ = hyp_alt_;
    }
  }
  void finish_record(const State& s, const Filter& out, std::uint64_t hyp, bool finite, bool predicted) {
    rec_.t = s.t;
    rec_.seq = s.seq;
    rec_.x_filt = pad_state(out.x());
    rec_.P_filt = pad_matrix(out.P());
    const bool same = hyp == last_hyp_;
    last_hyp_ = hyp;
    if (!finite) {
      // Nothing happened to the state: an exact link with F = I and no noise.
      rec_.segment_start = !same;
      rec_.x_pred = rec_.x_filt;
      rec_.P_pred = rec_.P_filt;
      rec_.F.setIdentity();
    } else if (predicted && same && hyp == pred_hyp_main_) {
      rec_.segment_start = false;
    } else if (predicted && same && hyp == pred_hyp_alt_) {
      rec_.segment_start = false;
      rec_.x_pred = alt_x_pred_;
      rec_.P_pred = alt_P_pred_;
      rec_.F = alt_F_;
    } else {
      rec_.segment_start = true;  // a (re)start, a time fault or a switch of hypothesis
    }
  }

  // The faulty sensors to exclude (N > 12 only): as many as keep A's remaining rows of
  // full column rank, up to kMaxExcluded, lowest index first.
  void update_exclusion() {
    excluded_k_ = 0;
    health_.excluded_mask = 0;
    if (n_ <= kZDim) return;
    const std::uint64_t faulty = sensors_.faulty_mask();
    for (int i = 0; i < n_ && excluded_k_ < kMaxExcluded && excluded_k_ < n_ - kZDim; ++i) {
      if (!((faulty >> i) & 1u)) continue;
      excluded_[static_cast<std::size_t>(excluded_k_++)] = i;
      if (!factor_exclusion()) --excluded_k_;  // the others cannot resolve z without it
    }
    factor_exclusion();
    for (int k = 0; k < excluded_k_; ++k)
      health_.excluded_mask |= std::uint64_t{1} << excluded_[static_cast<std::size_t>(k)];
  }
  // LU of (I - H_SS), padded to kMaxExcluded with the identity. False if singular.
  bool factor_exclusion() {
    ExMat m = ExMat::Identity();
    for (int a = 0; a < excluded_k_; ++a)
      for (int b = 0; b < excluded_k_; ++b)
        m(a, b) =
            (a == b ? 1.0 : 0.0) - hat_(excluded_[static_cast<std::size_t>(a)], excluded_[static_cast<std::size_t>(b)]);
    lu_.compute(m);
    return lu_.rank() == kMaxExcluded && lu_.rcond() > 1e-9;
  }
  // y_S <- y_S - (I - H_SS)^-1 e_S, e = (I - H)(y - a_o): the value the other sensors'
  // fit predicts for each excluded sensor, which leaves that fit unchanged.
  void exclude() {
    ExVec e = ExVec::Zero();
    for (int a = 0; a < excluded_k_; ++a) {
      const auto i = excluded_[static_cast<std::size_t>(a)];
      double fit = 0.0;
      for (int j = 0; j < n_; ++j) fit += hat_(i, j) * (y_(j) - offset_(j));
      e(a) = (y_(i) - offset_(i)) - fit;
    }
    const ExVec d = lu_.solve(e);
    for (int a = 0; a < excluded_k_; ++a) y_(excluded_[static_cast<std::size_t>(a)]) -= d(a);
  }

  // The still detector on y - a_o - d, then (filter.offset_tracking) the offset change d
  // from y - a_o, subtracted from y for the UKF. Returns whether the unit is still.
  bool track_still(double t) {
    const double dt = have_still_t_ ? t - t_still_ : 0.0;
    t_still_ = t;
    have_still_t_ = true;
    for (int i = 0; i < n_; ++i) e_(i) = y_(i) - cal_offset_(i) - offsets_.change()(i);
    const bool still = still_.observe(dt, e_);
    if (still) {
      ++health_.still_samples;
      health_.has_still = true;
      health_.last_still = t;
    }
    if (!cfg_.offset_tracking) return still;
    e_ += offsets_.change();
    offsets_.update(dt, still_.quiet(), e_);
    health_.offset_fault_mask = 0;
    for (int i = 0; i < n_; ++i) {
      const double d = offsets_.change()(i);
      y_(i) -= d;
      health_.offset_change[static_cast<std::size_t>(i)] = static_cast<float>(d);
      if (std::abs(d) > offset_limit_) health_.offset_fault_mask |= std::uint64_t{1} << i;
    }
    return still;
  }

  static std::vector<double> delays(const Model& model) {
    std::vector<double> d;
    for (const Sensor& sensor : model.sensors()) d.push_back(sensor.delay);
    return d;
  }

  static constexpr int kMaxExcluded = 8;
  using ExMat = Eigen::Matrix<double, kMaxExcluded, kMaxExcluded>;
  using ExVec = Eigen::Matrix<double, kMaxExcluded, 1>;
  using HatMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxSensors, kMaxSensors>;

  Filter ukf_;
  Filter alt_;
  StateAnnotator annotator_;
  bool resolving_ = false;
  double nis_main_ = 0.0, nis_alt_ = 0.0;
  double main_bias_ = 0.0;  // summed-NIS head start of the main hypothesis (keep_sign)
  // Smoother records (set_recording).
  bool recording_ = false;
  StepRecord rec_;
  std::uint64_t hyp_count_ = 0, hyp_main_ = 0, hyp_alt_ = 0, last_hyp_ = ~std::uint64_t{0};
  std::uint64_t pred_hyp_main_ = 0, pred_hyp_alt_ = 0;
  SVec alt_x_pred_ = SVec::Zero();
  SMat alt_P_pred_ = SMat::Identity();
  SMat alt_F_ = SMat::Identity();
  FilterConfig cfg_;
  typename Filter::YVec y_;
  EstimatorHealth health_;
  SensorHealth sensors_;
  NisMonitor nis_;
  int n_ = 0;
  HatMat hat_;
  Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxSensors, 1> offset_;
  std::array<int, kMaxExcluded> excluded_{};
  int excluded_k_ = 0;
  Eigen::FullPivLU<ExMat> lu_;
  bool started_ = false;
  double t_last_ = 0.0;
  double t_init_ = 0.0;
  Aligner aligner_;
  std::array<double, kMaxSensors> aligned_{};
  StillDetector still_;
  OffsetTracker offsets_;
  double offset_limit_;
  StillDetector::Vec cal_offset_, e_;
  bool have_still_t_ = false;
  double t_still_ = 0.0;
};

}  // namespace

Vec3 sign_confidence(const XVec& x, const XVec& sd, double std_scale) {
  Vec3 p;
  for (int i = 0; i < 3; ++i) {
    const double s = sd(kXW + i) * std_scale, m = std::abs(x(kXW + i));
    p(i) = s > 0.0 ? 0.5 * std::erfc(-m / (s * std::sqrt(2.0))) : 1.0;
  }
  return p;
}

std::unique_ptr<Estimator> make_estimator(const Model& model, const FilterConfig& cfg, const HealthConfig& health) {
  if (cfg.linear_accel) {
    if (model.size() == 12) return std::make_unique<UkfEstimator<12, kFMaxDim>>(model, cfg, health);
    return std::make_unique<UkfEstimator<Eigen::Dynamic, kFMaxDim>>(model, cfg, health);
  }
  if (model.size() == 12) return std::make_unique<UkfEstimator<12, kXDim>>(model, cfg, health);
  return std::make_unique<UkfEstimator<Eigen::Dynamic, kXDim>>(model, cfg, health);
}

}  // namespace gfimu
