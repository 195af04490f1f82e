// World-frame shooting reference for the CCR statics; see the header for the
// formulation. Everything numerical here is local to this file on purpose:
// the tests compare the main solver against it, so it must not share code
// (or mistakes) with src/.
#include "reference/world_frame_solver.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace ccr::reference {
namespace {

// ---------------------------------------------------------------- geometry

Mat3 crossMatrix(const Vec3& a) {
  Mat3 s;
  s << 0.0, -a(2), a(1), a(2), 0.0, -a(0), -a(1), a(0), 0.0;
  return s;
}

Mat3 rotationAboutD3(double angle_rad) {
  return Eigen::AngleAxisd(angle_rad, Vec3::UnitZ()).toRotationMatrix();
}

/// Rotation vector of a rotation matrix (inverse of the exponential map),
/// from the antisymmetric part (sin θ · axis) and the trace (1 + 2 cos θ);
/// near θ = π the axis comes from the symmetric part instead.
Vec3 rotationVector(const Mat3& R) {
  const Vec3 sin_axis = 0.5 * Vec3(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  const double cos_angle = std::clamp(0.5 * (R.trace() - 1.0), -1.0, 1.0);
  const double sin_angle = sin_axis.norm();
  const double angle = std::atan2(sin_angle, cos_angle);
  if (cos_angle > -0.5) {
    // θ/sin θ is smooth here; its series avoids 0/0 at θ = 0.
    const double ratio = sin_angle < 1e-6 ? 1.0 + angle * angle / 6.0 : angle / sin_angle;
    return ratio * sin_axis;
  }
  // R + Rᵀ = 2 cos θ I + 2 (1 − cos θ) a aᵀ: the largest diagonal gives a.
  const Mat3 outer = (0.5 * (R + R.transpose()) - cos_angle * Mat3::Identity()) / (1.0 - cos_angle);
  int k = 0;
  outer.diagonal().maxCoeff(&k);
  Vec3 axis = outer.col(k) / std::sqrt(std::max(outer(k, k), 1e-300));
  if (axis.dot(sin_axis) < 0.0) axis = -axis;
  return angle * axis.normalized();
}

/// Swing of the swing–twist split G = Rz(φ)·S about d3 (S's rotation
/// vector is normal to e3): φ = 2 atan2(q_z, q_w) for q the quaternion of G.
Mat3 swingAboutD3(const Mat3& G) {
  const Eigen::Quaterniond q(G);
  return rotationAboutD3(-2.0 * std::atan2(q.z(), q.w())) * G;
}

/// Exponential map (Rodrigues): the rotation by |v| about v/|v|; the
/// coefficients' series near v = 0 keep it smooth there.
Mat3 rotationFromVector(const Vec3& v) {
  const double angle = v.norm();
  const double a2 = angle * angle;
  const double sin_ratio = angle < 1e-4 ? 1.0 - a2 / 6.0 : std::sin(angle) / angle;
  const double cos_ratio = angle < 1e-4 ? 0.5 - a2 / 24.0 : (1.0 - std::cos(angle)) / a2;
  const Mat3 K = crossMatrix(v);
  return Mat3::Identity() + sin_ratio * K + cos_ratio * K * K;
}

/// Nearest rotation (polar factor); removes the integrator's tiny drift.
Mat3 nearestRotation(const Mat3& M) {
  Eigen::JacobiSVD<Mat3> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 R = svd.matrixU() * svd.matrixV().transpose();
  if (R.determinant() < 0.0) {
    Mat3 U = svd.matrixU();
    U.col(2) = -U.col(2);
    R = U * svd.matrixV().transpose();
  }
  return R;
}

// ------------------------------------------------------------- the model

/// A piece of rod of uniform properties (one segment).
struct Piece {
  double length_mm = 0.0;
  Vec3 compliance = Vec3::Zero();    ///< K⁻¹ = 1/(EI1, EI2, GJ)
  Vec3 precurvature = Vec3::Zero();  ///< u⁰ incl. the knob's (0, κ, 0)
  /// K_se⁻¹ = (1/GA, 1/GA, 1/EA) of a Cosserat segment; zero: the
  /// inextensible, unshearable Kirchhoff rod (v = e3).
  Vec3 shear_compliance = Vec3::Zero();
};

struct PointRef {
  int robot = -1;
  int segment = -1;  ///< index: the point is this segment's distal end
  int object = -1;
  bool isObject() const { return object >= 0; }
  bool is(int r, int s) const { return robot == r && segment == s; }
};

struct RobotModel {
  Vec3 base_position = Vec3::Zero();
  Mat3 base_rotation = Mat3::Identity();  ///< base.orientation · Rz(rotation)
  std::vector<Piece> pieces;
  double length_mm = 0.0;
  /// The robot holds a free object: along the path it stretches and shears
  /// with the extra compliance (1 − t)·c (ReferenceOptions::path_rod_compliance).
  bool path_compliant = false;
};

struct LoadModel {
  PointRef at;
  Vec3 point_mm = Vec3::Zero();  ///< objects only, object frame
  Vec3 force_n = Vec3::Zero();
  Vec3 moment_nmm = Vec3::Zero();
  bool local = false;
};

struct CouplingModel {
  bool revolute = false;
  bool spherical = false;  ///< position closed, no moment: l_c = 0
  PointRef a, b;
  Vec3 offset_mm = Vec3::Zero();
  Mat3 relative = Mat3::Identity();
  int places_object = -1;  ///< this coupling fixes that object's frame
  Vec3 free_position_gap = Vec3::Zero();
  Vec3 free_rotation_gap = Vec3::Zero();
};

struct ObjectModel {
  int placing_coupling = -1;
  bool object_is_a = true;
  int angle_unknown = -1;      ///< index of the revolute's free axial angle
  std::vector<int> couplings;  ///< every coupling that names it
  /// A free object: its pose is 6 unknowns from pose_unknown on, position
  /// (mm, world) and a rotation vector θ (rad, world) with R = exp(θ)·R_start.
  bool free = false;
  int pose_unknown = -1;
  Mat3 start_rotation = Mat3::Identity();
};

struct PointPose {
  Vec3 position = Vec3::Zero();
  Mat3 rotation = Mat3::Identity();
};

/// State integrated along a piece: P (3), R column-major (9), m_w (3),
/// elastic energy (1). n_w is constant on a piece and travels separately.
using RodState = Eigen::Matrix<double, 16, 1>;

struct SystemState {
  std::vector<std::vector<PointPose>> segment_end;  ///< [robot][segment]
  std::vector<Vec3> tip_force_n, tip_moment_nmm;    ///< beyond each tip (zero at equilibrium)
  std::vector<double> robot_energy_nmm;
  std::vector<PointPose> object;
  Eigen::VectorXd residual;  ///< dimensionless
  double elastic_energy_nmm = 0.0;
  double max_position_gap_mm = 0.0;
  double max_orientation_gap_rad = 0.0;
};

class WorldFrameSystem {
 public:
  WorldFrameSystem(const CaseSpec& spec, const ReferenceOptions& options);

  int unknownCount() const { return unknown_count_; }
  int robotCount() const { return static_cast<int>(robots_.size()); }
  int couplingCount() const { return static_cast<int>(couplings_.size()); }
  /// physical unknown = scale ⊙ dimensionless unknown
  const Eigen::VectorXd& unknownScale() const { return unknown_scale_; }
  /// The unknowns of the free, unloaded system at t = 0 (physical units):
  /// zero but for the free objects' start positions.
  const Eigen::VectorXd& startUnknowns() const { return start_unknowns_; }
  bool objectIsFree(int o) const { return objects_[o].free; }
  const Mat3& objectStartRotation(int o) const { return objects_[o].start_rotation; }

  /// One shooting pass of every robot, then objects and residuals. With
  /// `reshoot`, only those robots are integrated again and the others are
  /// taken from `state` (an evaluation at the same t whose unknowns differ
  /// only in ones that do not act on them; see robotsActedOnBy).
  void evaluate(const Eigen::VectorXd& unknowns, double t, SystemState& state,
                const std::vector<int>* reshoot = nullptr) const;

  /// Robots whose shooting depends on unknown k: a base wrench acts on its
  /// robot, a joint wrench on the robots of its two points.
  const std::vector<int>& robotsActedOnBy(int k) const { return acted_on_[k]; }

  /// Samples robot i at the given arc lengths (s⁻ convention at jumps).
  std::vector<ReferenceShapeSample> sample(const Eigen::VectorXd& unknowns, double t, int robot,
                                           const std::vector<double>& s_mm) const;

 private:
  PointRef resolve(const PointSpec& p, const std::string& where) const;
  void shootRobot(int i, const Eigen::VectorXd& x, double t, std::vector<PointPose>& ends, Vec3& tip_force,
                  Vec3& tip_moment, double& energy, const std::vector<double>* samples,
                  std::vector<ReferenceShapeSample>* sampled) const;
  RodState integrate(const Piece& piece, const RodState& y0, const Vec3& force_w, double length,
                     double& step) const;
  PointPose pose(const PointRef& p, const SystemState& state) const;
  /// Orientation gap in a's joint frame: log((R_a R_rel)ᵀ R_b) for a WELD;
  /// for AXIAL_REVOLUTE the same of the swing S in (R_a R_rel)ᵀ R_b = Rz(φ)·S
  /// (third component zero), so the axial angle φ never counts as a gap.
  Vec3 rotationGap(const CouplingModel& c, const PointPose& a, const PointPose& b) const;
  /// Start pose of free object o from the free robots in `state`: the
  /// least-squares rigid fit (Kabsch) of its attachment points onto the
  /// points that hold them, if three or more are not on one line; else the
  /// rotation its first WELD or AXIAL_REVOLUTE joint gives it, and the
  /// position that fits the attachment points best for that rotation.
  PointPose fitStartPose(int o, const SystemState& state) const;

  std::vector<RobotModel> robots_;
  std::vector<LoadModel> loads_;
  std::vector<CouplingModel> couplings_;
  std::vector<ObjectModel> objects_;
  std::vector<std::string> robot_names_, object_names_;
  const CaseSpec* spec_ = nullptr;
  double rtol_ = 1e-12;
  double path_rod_compliance_ = 0.25;
  RevoluteGap revolute_gap_ = RevoluteGap::kSwing;
  double length_scale_mm_ = 1.0;
  double force_scale_n_ = 1.0;
  double moment_scale_nmm_ = 1.0;
  int unknown_count_ = 0;
  int residual_count_ = 0;
  Eigen::VectorXd unknown_scale_;
  Eigen::VectorXd start_unknowns_;
  std::vector<std::vector<int>> acted_on_;
};

WorldFrameSystem::WorldFrameSystem(const CaseSpec& spec, const ReferenceOptions& options)
    : spec_(&spec),
      rtol_(options.rtol),
      path_rod_compliance_(options.path_rod_compliance),
      revolute_gap_(options.revolute_gap) {
  double rigidity_sum = 0.0;
  double length_sum = 0.0;
  for (const RobotSpec& r : spec.robots) {
    RobotModel robot;
    robot.base_position = r.base.position_mm;
    robot.base_rotation =
        r.base.orientation.normalized().toRotationMatrix() * rotationAboutD3(r.actuation.rotation_rad);
    double weighted_rigidity = 0.0;
    for (std::size_t j = 0; j < r.segments.size(); ++j) {
      const SegmentSpec& s = r.segments[j];
      Piece piece;
      piece.length_mm = (j == 0) ? r.actuation.insertion_mm : s.length_mm;
      piece.compliance = Vec3(1.0 / s.ei1_nmm2, 1.0 / s.ei2_nmm2, 1.0 / s.gj_nmm2);
      piece.precurvature = s.precurvature_per_mm;
      if (s.steerable) piece.precurvature += Vec3(0.0, r.actuation.curvature_per_mm, 0.0);
      if (s.ea_n && s.ga_n) piece.shear_compliance = Vec3(1.0 / *s.ga_n, 1.0 / *s.ga_n, 1.0 / *s.ea_n);
      robot.length_mm += piece.length_mm;
      weighted_rigidity += piece.length_mm * 0.5 * (s.ei1_nmm2 + s.ei2_nmm2);
      robot.pieces.push_back(piece);
    }
    if (robot.pieces.empty()) throw std::invalid_argument("robot " + r.name + " has no segments");
    if (robot.length_mm > 0.0) {
      rigidity_sum += weighted_rigidity / robot.length_mm;
      length_sum += robot.length_mm;
    }
    robots_.push_back(robot);
    robot_names_.push_back(r.name);
  }
  for (const ObjectSpec& o : spec.objects) object_names_.push_back(o.name);
  // Scales only make the Newton unknowns and residuals dimensionless.
  if (length_sum > 0.0) {
    length_scale_mm_ = length_sum / robots_.size();
    const double rigidity = rigidity_sum / robots_.size();
    force_scale_n_ = rigidity / (length_scale_mm_ * length_scale_mm_);
    moment_scale_nmm_ = rigidity / length_scale_mm_;
  }

  for (std::size_t k = 0; k < spec.loads.size(); ++k) {
    const LoadSpec& l = spec.loads[k];
    LoadModel load;
    load.at = resolve(l.at, "loads[" + std::to_string(k) + "]");
    load.point_mm = l.point_mm;
    load.force_n = l.force_n;
    load.moment_nmm = l.moment_nmm;
    load.local = l.frame == LoadFrame::kLocal;
    loads_.push_back(load);
  }

  objects_.resize(spec.objects.size());
  for (std::size_t c = 0; c < spec.couplings.size(); ++c) {
    const CouplingSpec& cs = spec.couplings[c];
    const std::string where = "couplings[" + std::to_string(c) + "]";
    CouplingModel coupling;
    coupling.revolute = cs.kind == CouplingKind::kAxialRevolute;
    coupling.spherical = cs.kind == CouplingKind::kSpherical;
    coupling.a = resolve(cs.a, where + ".a");
    coupling.b = resolve(cs.b, where + ".b");
    coupling.offset_mm = cs.offset_mm;
    coupling.relative = cs.relative_orientation.normalized().toRotationMatrix();
    for (const PointRef* end : {&coupling.a, &coupling.b})
      if (end->isObject()) objects_[end->object].couplings.push_back(static_cast<int>(c));
    couplings_.push_back(coupling);
  }
  // Which objects are free: every one if asked; else one held by three or
  // more couplings (a platform: placing it rigidly by one leg would close
  // the others' gaps along legs that start straight and unstretchable) or
  // first held by a SPHERICAL joint (which cannot place it).
  for (std::size_t o = 0; o < objects_.size(); ++o) {
    ObjectModel& object = objects_[o];
    if (object.couplings.empty())
      throw std::invalid_argument("object " + object_names_[o] + " is held by no coupling");
    object.free = options.free_objects || object.couplings.size() >= 3 ||
                  couplings_[object.couplings.front()].spherical;
  }
  // Any other object's frame is fixed by the first coupling that names it.
  for (std::size_t c = 0; c < couplings_.size(); ++c) {
    CouplingModel& coupling = couplings_[c];
    for (const PointRef* end : {&coupling.a, &coupling.b}) {
      if (!end->isObject()) continue;
      ObjectModel& object = objects_[end->object];
      if (!object.free && object.placing_coupling < 0 && coupling.places_object < 0) {
        object.placing_coupling = static_cast<int>(c);
        object.object_is_a = (end == &coupling.a);
        coupling.places_object = end->object;
      }
    }
  }
  for (std::size_t o = 0; o < objects_.size(); ++o)
    if (!objects_[o].free && objects_[o].placing_coupling < 0)
      throw std::invalid_argument("object " + object_names_[o] + " is placed by no coupling");
  for (const ObjectModel& object : objects_) {
    if (!object.free) continue;
    for (int c : object.couplings)
      for (const PointRef* end : {&couplings_[c].a, &couplings_[c].b})
        if (!end->isObject()) robots_[end->robot].path_compliant = true;
  }

  unknown_count_ = 6 * static_cast<int>(robots_.size() + couplings_.size());
  for (ObjectModel& o : objects_) {
    if (o.free) {
      o.pose_unknown = unknown_count_;
      unknown_count_ += 6;
    } else if (couplings_[o.placing_coupling].revolute) {
      o.angle_unknown = unknown_count_++;
    }
  }
  unknown_scale_ = Eigen::VectorXd::Ones(unknown_count_);
  for (std::size_t k = 0; k < robots_.size() + couplings_.size(); ++k) {
    unknown_scale_.segment<3>(6 * k).setConstant(force_scale_n_);
    unknown_scale_.segment<3>(6 * k + 3).setConstant(moment_scale_nmm_);
  }
  for (const ObjectModel& o : objects_)
    if (o.free) unknown_scale_.segment<3>(o.pose_unknown).setConstant(length_scale_mm_);  // θ: rad
  residual_count_ = unknown_count_;
  acted_on_.assign(unknown_count_, {});  // a free object's pose acts on no robot's shooting
  for (std::size_t k = 0; k < 6 * robots_.size(); ++k) acted_on_[k] = {static_cast<int>(k / 6)};
  for (std::size_t c = 0; c < couplings_.size(); ++c)
    for (int k = 0; k < 6; ++k)
      for (const PointRef* end : {&couplings_[c].a, &couplings_[c].b})
        if (!end->isObject()) acted_on_[6 * (robots_.size() + c) + k].push_back(end->robot);

  // The free, unloaded system: every wrench zero, the free objects where
  // the free robots' points put them (fitted in order, so one held through
  // another free object sees that one's start pose).
  start_unknowns_ = Eigen::VectorXd::Zero(unknown_count_);
  SystemState free_state;
  for (std::size_t o = 0; o < objects_.size(); ++o) {
    if (!objects_[o].free) continue;
    evaluate(start_unknowns_, 0.0, free_state);
    const PointPose start = fitStartPose(static_cast<int>(o), free_state);
    objects_[o].start_rotation = start.rotation;
    start_unknowns_.segment<3>(objects_[o].pose_unknown) = start.position;
  }
  // Free gaps: measured there.
  evaluate(start_unknowns_, 0.0, free_state);
  for (CouplingModel& c : couplings_) {
    if (c.places_object >= 0) continue;
    const PointPose a = pose(c.a, free_state), b = pose(c.b, free_state);
    c.free_position_gap = a.rotation.transpose() * (a.position + a.rotation * c.offset_mm - b.position);
    c.free_rotation_gap = rotationGap(c, a, b);
  }
}

PointRef WorldFrameSystem::resolve(const PointSpec& p, const std::string& where) const {
  PointRef ref;
  if (p.isObject()) {
    const auto it = std::find(object_names_.begin(), object_names_.end(), p.object);
    if (it == object_names_.end()) throw std::invalid_argument(where + ": unknown object " + p.object);
    ref.object = static_cast<int>(it - object_names_.begin());
    return ref;
  }
  const auto it = std::find(robot_names_.begin(), robot_names_.end(), p.robot);
  if (it == robot_names_.end()) throw std::invalid_argument(where + ": unknown robot " + p.robot);
  ref.robot = static_cast<int>(it - robot_names_.begin());
  const std::vector<SegmentSpec>& segments = spec_->robots[ref.robot].segments;
  for (std::size_t j = 0; j < segments.size(); ++j)
    if (segments[j].name == p.segment_end) ref.segment = static_cast<int>(j);
  if (ref.segment < 0 && (p.segment_end == "tip" || p.segment_end.empty()))
    ref.segment = static_cast<int>(segments.size()) - 1;
  if (ref.segment < 0) throw std::invalid_argument(where + ": unknown segment " + p.segment_end);
  return ref;
}

// --------------------------------------------- Dormand–Prince 5(4) along a rod

/// Right-hand side of the world-frame rod equations (header): P' = R v,
/// R' = R û, u = K⁻¹ Rᵀ m_w + u⁰, v = K_se⁻¹ Rᵀ n_w + e3 (v = e3 for a
/// Kirchhoff piece), m_w' = −P' × n_w, E' = ½ (u−u⁰)ᵀK(u−u⁰) + ½ (v−e3)ᵀK_se(v−e3).
RodState rodDerivative(const Piece& piece, const RodState& y, const Vec3& force_w) {
  const Eigen::Map<const Mat3> R(y.data() + 3);
  const Vec3 moment_local = R.transpose() * y.segment<3>(12);
  const Vec3 bending = piece.compliance.cwiseProduct(moment_local);  // u − u⁰
  const Vec3 u = bending + piece.precurvature;
  const Vec3 force_local = R.transpose() * force_w;
  const Vec3 strain = piece.shear_compliance.cwiseProduct(force_local);  // v − e3
  RodState dy;
  const Vec3 tangent = R * (strain + Vec3::UnitZ());
  dy.segment<3>(0) = tangent;
  Eigen::Map<Mat3>(dy.data() + 3) = R * crossMatrix(u);
  dy.segment<3>(12) = -tangent.cross(force_w);
  dy(15) = 0.5 * bending.dot(moment_local) + 0.5 * strain.dot(force_local);
  return dy;
}

RodState WorldFrameSystem::integrate(const Piece& piece, const RodState& y0, const Vec3& force_w,
                                     double length, double& step) const {
  // Butcher tableau of Dormand & Prince (1980), 5th-order solution with an
  // embedded 4th-order estimate; first-same-as-last.
  static constexpr double c2 = 1.0 / 5, c3 = 3.0 / 10, c4 = 4.0 / 5, c5 = 8.0 / 9;
  static constexpr double a21 = 1.0 / 5;
  static constexpr double a31 = 3.0 / 40, a32 = 9.0 / 40;
  static constexpr double a41 = 44.0 / 45, a42 = -56.0 / 15, a43 = 32.0 / 9;
  static constexpr double a51 = 19372.0 / 6561, a52 = -25360.0 / 2187, a53 = 64448.0 / 6561,
                          a54 = -212.0 / 729;
  static constexpr double a61 = 9017.0 / 3168, a62 = -355.0 / 33, a63 = 46732.0 / 5247, a64 = 49.0 / 176,
                          a65 = -5103.0 / 18656;
  static constexpr double b1 = 35.0 / 384, b3 = 500.0 / 1113, b4 = 125.0 / 192, b5 = -2187.0 / 6784,
                          b6 = 11.0 / 84;
  // error weights: b − b̂ (b̂: 5179/57600, 0, 7571/16695, 393/640, −92097/339200, 187/2100, 1/40)
  static constexpr double e1 = b1 - 5179.0 / 57600, e3 = b3 - 7571.0 / 16695, e4 = b4 - 393.0 / 640,
                          e5 = b5 + 92097.0 / 339200, e6 = b6 - 187.0 / 2100, e7 = -1.0 / 40;
  (void)c2, (void)c3, (void)c4, (void)c5;  // the system is autonomous in s

  // Absolute tolerance per component: rtol times the quantity's scale.
  RodState atol;
  atol.segment<3>(0).setConstant(rtol_ * length_scale_mm_);
  atol.segment<9>(3).setConstant(rtol_);
  atol.segment<3>(12).setConstant(rtol_ * moment_scale_nmm_);
  atol(15) = rtol_ * moment_scale_nmm_ * length_scale_mm_;

  RodState y = y0;
  if (step <= 0.0) step = std::min(length, 0.5);
  double s = 0.0;
  RodState k1 = rodDerivative(piece, y, force_w);
  int guard = 0;
  while (s < length) {
    if (++guard > 10000000) throw std::runtime_error("reference integrator: too many steps");
    const bool last = s + step >= length * (1.0 - 1e-14);
    const double h = last ? length - s : step;
    const RodState k2 = rodDerivative(piece, y + h * (a21 * k1), force_w);
    const RodState k3 = rodDerivative(piece, y + h * (a31 * k1 + a32 * k2), force_w);
    const RodState k4 = rodDerivative(piece, y + h * (a41 * k1 + a42 * k2 + a43 * k3), force_w);
    const RodState k5 = rodDerivative(piece, y + h * (a51 * k1 + a52 * k2 + a53 * k3 + a54 * k4), force_w);
    const RodState k6 =
        rodDerivative(piece, y + h * (a61 * k1 + a62 * k2 + a63 * k3 + a64 * k4 + a65 * k5), force_w);
    const RodState y_new = y + h * (b1 * k1 + b3 * k3 + b4 * k4 + b5 * k5 + b6 * k6);
    const RodState k7 = rodDerivative(piece, y_new, force_w);
    const RodState error = h * (e1 * k1 + e3 * k3 + e4 * k4 + e5 * k5 + e6 * k6 + e7 * k7);
    double norm2 = 0.0;
    for (int i = 0; i < 16; ++i) {
      const double tol = atol(i) + rtol_ * std::max(std::abs(y(i)), std::abs(y_new(i)));
      norm2 += (error(i) / tol) * (error(i) / tol);
    }
    const double err = std::sqrt(norm2 / 16.0);
    if (!std::isfinite(err)) throw std::runtime_error("reference integrator: non-finite state");
    const double factor = err == 0.0 ? 5.0 : std::clamp(0.9 * std::pow(err, -0.2), 0.2, 5.0);
    if (err <= 1.0) {
      s = last ? length : s + h;
      y = y_new;
      k1 = k7;
      // A shortened last step does not shrink the step carried onward.
      if (!last || h >= step) step = h * factor;
    } else {
      step = h * factor;
    }
  }
  return y;
}

// ------------------------------------------------------------ shooting

void WorldFrameSystem::shootRobot(int i, const Eigen::VectorXd& x, double t, std::vector<PointPose>& ends,
                                  Vec3& tip_force, Vec3& tip_moment, double& energy,
                                  const std::vector<double>* samples,
                                  std::vector<ReferenceShapeSample>* sampled) const {
  const RobotModel& robot = robots_[i];
  Vec3 force_w = x.segment<3>(6 * i);  // n_w(0⁺)
  RodState y;
  y.segment<3>(0) = robot.base_position;
  Eigen::Map<Mat3>(y.data() + 3) = robot.base_rotation;
  y.segment<3>(12) = x.segment<3>(6 * i + 3);  // m_w(0⁺)
  y(15) = 0.0;
  ends.resize(robot.pieces.size());
  double step = 0.0;
  double s_start = 0.0;
  std::size_t next_sample = 0;
  auto record = [&](double s) {
    ReferenceShapeSample sample;
    sample.s_mm = s;
    sample.position_mm = y.segment<3>(0);
    sample.rotation = Eigen::Map<const Mat3>(y.data() + 3);
    sample.force_n = force_w;
    sample.moment_nmm = y.segment<3>(12);
    sampled->push_back(sample);
  };
  if (samples)
    while (next_sample < samples->size() && (*samples)[next_sample] <= 0.0) {
      record(0.0);
      ++next_sample;
    }

  for (std::size_t j = 0; j < robot.pieces.size(); ++j) {
    Piece piece = robot.pieces[j];
    // The path's own regularisation (header): stretch and shear (1 − t)·c.
    if (robot.path_compliant && t < 1.0)
      piece.shear_compliance += Vec3::Constant((1.0 - t) * path_rod_compliance_ / force_scale_n_);
    const double s_end = s_start + piece.length_mm;
    double s = s_start;
    if (samples) {
      while (next_sample < samples->size() && (*samples)[next_sample] <= s_end) {
        const double target = std::max((*samples)[next_sample], s);
        if (target > s) y = integrate(piece, y, force_w, target - s, step);
        s = target;
        record(s);
        ++next_sample;
      }
    }
    if (s_end > s) y = integrate(piece, y, force_w, s_end - s, step);
    Eigen::Map<Mat3> R_map(y.data() + 3);
    const Mat3 R = nearestRotation(R_map);
    R_map = R;
    ends[j].position = y.segment<3>(0);
    ends[j].rotation = R;

    // Point wrenches at this segment end: n(s⁺) = n(s⁻) − F, m(s⁺) = m(s⁻) − L.
    Vec3 moment_w = y.segment<3>(12);
    for (const LoadModel& load : loads_) {
      if (!load.at.is(i, static_cast<int>(j))) continue;
      force_w -= t * (load.local ? Vec3(R * load.force_n) : load.force_n);
      moment_w -= t * (load.local ? Vec3(R * load.moment_nmm) : load.moment_nmm);
    }
    for (std::size_t c = 0; c < couplings_.size(); ++c) {
      const CouplingModel& coupling = couplings_[c];
      const Vec3 f_c = x.segment<3>(6 * (robots_.size() + c));
      const Vec3 l_c = x.segment<3>(6 * (robots_.size() + c) + 3);
      if (coupling.b.is(i, static_cast<int>(j))) {  // the joint's wrench on b
        force_w -= f_c;
        moment_w -= l_c;
      }
      if (coupling.a.is(i, static_cast<int>(j))) {
        // On a: −f_c and −l_c − d × f_c, d = P_b − P_a from the position condition.
        const Vec3 arm = R * (coupling.offset_mm - (1.0 - t) * coupling.free_position_gap);
        force_w += f_c;
        moment_w += l_c + arm.cross(f_c);
      }
    }
    y.segment<3>(12) = moment_w;
    s_start = s_end;
  }
  tip_force = force_w;
  tip_moment = y.segment<3>(12);
  energy = y(15);
}

PointPose WorldFrameSystem::pose(const PointRef& p, const SystemState& state) const {
  if (p.isObject()) return state.object[p.object];
  return state.segment_end[p.robot][p.segment];
}

Vec3 WorldFrameSystem::rotationGap(const CouplingModel& c, const PointPose& a, const PointPose& b) const {
  const Mat3 relative_error = (a.rotation * c.relative).transpose() * b.rotation;
  const bool swing = c.revolute && revolute_gap_ == RevoluteGap::kSwing;
  return rotationVector(swing ? swingAboutD3(relative_error) : relative_error);
}

PointPose WorldFrameSystem::fitStartPose(int o, const SystemState& state) const {
  // Attachment points: in the object frame (body) and where the other end
  // of each joint holds them (world).
  std::vector<Vec3> body, world;
  int first_oriented = -1;
  Mat3 first_rotation = Mat3::Identity();
  for (int c : objects_[o].couplings) {
    const CouplingModel& k = couplings_[c];
    const bool object_is_a = k.a.object == o;
    const PointPose other = pose(object_is_a ? k.b : k.a, state);
    Mat3 implied;
    if (object_is_a) {  // P_b = P_o + R_o r, R_b = R_o R_rel
      body.push_back(k.offset_mm);
      world.push_back(other.position);
      implied = other.rotation * k.relative.transpose();
    } else {  // P_o = P_a + R_a r, R_o = R_a R_rel
      body.push_back(Vec3::Zero());
      world.push_back(other.position + other.rotation * k.offset_mm);
      implied = other.rotation * k.relative;
    }
    if (!k.spherical && first_oriented < 0) {
      first_oriented = c;
      first_rotation = implied;
    }
  }
  const double count = static_cast<double>(body.size());
  Vec3 body_mean = Vec3::Zero(), world_mean = Vec3::Zero();
  for (std::size_t k = 0; k < body.size(); ++k) {
    body_mean += body[k] / count;
    world_mean += world[k] / count;
  }
  // Kabsch: R minimising Σ |R (b_k − b̄) − (w_k − w̄)|², from the SVD of
  // H = Σ (b_k − b̄)(w_k − w̄)ᵀ = U S Vᵀ: R = V diag(1, 1, ±1) Uᵀ.
  Mat3 H = Mat3::Zero();
  for (std::size_t k = 0; k < body.size(); ++k)
    H += (body[k] - body_mean) * (world[k] - world_mean).transpose();
  Eigen::JacobiSVD<Mat3> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  PointPose start;
  const Vec3 s = svd.singularValues();
  if (s(1) > 1e-9 * std::max(s(0), 1e-300)) {
    Mat3 D = Mat3::Identity();
    D(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0.0 ? -1.0 : 1.0;
    start.rotation = svd.matrixV() * D * svd.matrixU().transpose();
  } else {
    start.rotation = first_rotation;  // two points (or one line): the first oriented joint's
  }
  start.position = world_mean - start.rotation * body_mean;
  return start;
}

void WorldFrameSystem::evaluate(const Eigen::VectorXd& x, double t, SystemState& state,
                                const std::vector<int>* reshoot) const {
  state.residual.setZero(residual_count_);
  if (!reshoot) {
    state.segment_end.resize(robots_.size());
    state.tip_force_n.resize(robots_.size());
    state.tip_moment_nmm.resize(robots_.size());
    state.robot_energy_nmm.resize(robots_.size());
  }
  for (int i = 0; i < robotCount(); ++i)
    if (!reshoot || std::find(reshoot->begin(), reshoot->end(), i) != reshoot->end())
      shootRobot(i, x, t, state.segment_end[i], state.tip_force_n[i], state.tip_moment_nmm[i],
                 state.robot_energy_nmm[i], nullptr, nullptr);
  state.elastic_energy_nmm = 0.0;
  int row = 0;
  for (int i = 0; i < robotCount(); ++i) {
    // Free tip: nothing beyond the tip's own point wrenches.
    state.residual.segment<3>(row) = state.tip_force_n[i] / force_scale_n_;
    state.residual.segment<3>(row + 3) = state.tip_moment_nmm[i] / moment_scale_nmm_;
    state.elastic_energy_nmm += state.robot_energy_nmm[i];
    row += 6;
  }

  // Objects sit where their placing coupling puts them (zero gap all along);
  // placing through another object needs that one first.
  state.object.assign(objects_.size(), PointPose());
  std::vector<bool> placed(objects_.size(), false);
  for (std::size_t o = 0; o < objects_.size(); ++o) {
    const ObjectModel& object = objects_[o];
    if (!object.free) continue;
    state.object[o].position = x.segment<3>(object.pose_unknown);
    state.object[o].rotation =
        rotationFromVector(x.segment<3>(object.pose_unknown + 3)) * object.start_rotation;
    placed[o] = true;
  }
  for (std::size_t pass = 0; pass <= objects_.size(); ++pass) {
    for (std::size_t o = 0; o < objects_.size(); ++o) {
      if (placed[o]) continue;
      const ObjectModel& object = objects_[o];
      const CouplingModel& c = couplings_[object.placing_coupling];
      const PointRef& other = object.object_is_a ? c.b : c.a;
      if (other.isObject() && !placed[other.object]) continue;
      const PointPose q = pose(other, state);
      const Mat3 axial =
          object.angle_unknown >= 0 ? rotationAboutD3(x(object.angle_unknown)) : Mat3::Identity();
      PointPose& p = state.object[o];
      if (object.object_is_a) {  // R_b = R_a R_rel Rz(φ), P_b = P_a + R_a r
        p.rotation = q.rotation * axial.transpose() * c.relative.transpose();
        p.position = q.position - p.rotation * c.offset_mm;
      } else {
        p.rotation = q.rotation * c.relative * axial;
        p.position = q.position + q.rotation * c.offset_mm;
      }
      placed[o] = true;
    }
  }
  if (std::find(placed.begin(), placed.end(), false) != placed.end())
    throw std::invalid_argument("objects place each other in a cycle");

  // Coupling closure along the path.
  state.max_position_gap_mm = 0.0;
  state.max_orientation_gap_rad = 0.0;
  for (std::size_t c = 0; c < couplings_.size(); ++c) {
    const CouplingModel& coupling = couplings_[c];
    const PointPose a = pose(coupling.a, state), b = pose(coupling.b, state);
    const Vec3 position_gap =
        a.rotation.transpose() * (a.position + a.rotation * coupling.offset_mm - b.position);
    const Vec3 rotation_gap = rotationGap(coupling, a, b);
    state.max_position_gap_mm = std::max(state.max_position_gap_mm, position_gap.norm());
    if (!coupling.spherical)
      state.max_orientation_gap_rad =
          std::max(state.max_orientation_gap_rad,
                   coupling.revolute ? rotation_gap.head<2>().norm() : rotation_gap.norm());
    if (coupling.places_object >= 0) continue;
    state.residual.segment<3>(row) =
        (position_gap - (1.0 - t) * coupling.free_position_gap) / length_scale_mm_;
    const Vec3 rotation_residual = rotation_gap - (1.0 - t) * coupling.free_rotation_gap;
    if (coupling.spherical) {
      // Every relative rotation is free: no moment on b at all.
      const Vec3 l_c = x.segment<3>(6 * (robots_.size() + c) + 3);
      state.residual.segment<3>(row + 3) = l_c / moment_scale_nmm_;
    } else if (coupling.revolute) {
      // Rotation about the joint axis is free: the swing's two components,
      // and no moment about b's d3 (the axial moment of b's local frame).
      const Vec3 l_c = x.segment<3>(6 * (robots_.size() + c) + 3);
      state.residual.segment<2>(row + 3) = rotation_residual.head<2>();
      state.residual(row + 5) = l_c.dot(b.rotation.col(2)) / moment_scale_nmm_;
    } else {
      state.residual.segment<3>(row + 3) = rotation_residual;
    }
    row += 6;
  }

  // Object equilibrium: force and moment about the object's origin.
  for (std::size_t o = 0; o < objects_.size(); ++o) {
    const PointPose& p = state.object[o];
    Vec3 force = Vec3::Zero(), moment = Vec3::Zero();
    for (const LoadModel& load : loads_) {
      if (load.at.object != static_cast<int>(o)) continue;
      const Vec3 f = load.local ? Vec3(p.rotation * load.force_n) : load.force_n;
      const Vec3 l = load.local ? Vec3(p.rotation * load.moment_nmm) : load.moment_nmm;
      force += t * f;
      moment += t * (l + (p.rotation * load.point_mm).cross(f));
    }
    for (std::size_t c = 0; c < couplings_.size(); ++c) {
      const CouplingModel& coupling = couplings_[c];
      const Vec3 f_c = x.segment<3>(6 * (robots_.size() + c));
      const Vec3 l_c = x.segment<3>(6 * (robots_.size() + c) + 3);
      if (coupling.b.object == static_cast<int>(o)) {
        force += f_c;
        moment += l_c;
      }
      if (coupling.a.object == static_cast<int>(o)) {
        const Vec3 arm = pose(coupling.b, state).position - p.position;
        force -= f_c;
        moment -= l_c + arm.cross(f_c);
      }
    }
    state.residual.segment<3>(row) = force / force_scale_n_;
    state.residual.segment<3>(row + 3) = moment / moment_scale_nmm_;
    row += 6;
    if (objects_[o].angle_unknown >= 0) {
      const CouplingModel& c = couplings_[objects_[o].placing_coupling];
      const Vec3 l_c = x.segment<3>(6 * (robots_.size() + objects_[o].placing_coupling) + 3);
      state.residual(row++) = l_c.dot(pose(c.b, state).rotation.col(2)) / moment_scale_nmm_;
    }
  }
  if (row != residual_count_) throw std::logic_error("reference: residual count mismatch");
}

std::vector<ReferenceShapeSample> WorldFrameSystem::sample(const Eigen::VectorXd& x, double t, int robot,
                                                           const std::vector<double>& s_mm) const {
  if (robot < 0 || robot >= robotCount()) throw std::invalid_argument("sampleReferenceShape: no such robot");
  if (!std::is_sorted(s_mm.begin(), s_mm.end()))
    throw std::invalid_argument("sampleReferenceShape: arc lengths must ascend");
  std::vector<PointPose> ends;
  Vec3 tip_force, tip_moment;
  double energy = 0.0;
  std::vector<ReferenceShapeSample> out;
  shootRobot(robot, x, t, ends, tip_force, tip_moment, energy, &s_mm, &out);
  return out;
}

// ------------------------------------------------------ Newton and the path

class PathFollower {
 public:
  PathFollower(const WorldFrameSystem& system, const ReferenceOptions& options)
      : system_(system), options_(options) {}

  Eigen::VectorXd residual(const Eigen::VectorXd& z, double t) const {
    system_.evaluate(system_.unknownScale().cwiseProduct(z), t, state_);
    return state_.residual;
  }

  /// Forward-difference Jacobian ∂F/∂z at (z, t), F = residual(z, t); each
  /// column integrates again only the robots its unknown acts on.
  Eigen::MatrixXd jacobian(const Eigen::VectorXd& z, double t, const Eigen::VectorXd& F) const {
    const int n = static_cast<int>(z.size());
    Eigen::MatrixXd J(F.size(), n);
    const Eigen::VectorXd x = system_.unknownScale().cwiseProduct(z);
    SystemState base;
    system_.evaluate(x, t, base);
    SystemState perturbed;
    for (int k = 0; k < n; ++k) {
      Eigen::VectorXd xk = x;
      const double h = options_.fd_step * std::max(1.0, std::abs(z(k)));
      xk(k) += h * system_.unknownScale()(k);
      perturbed = base;
      system_.evaluate(xk, t, perturbed, &system_.robotsActedOnBy(k));
      J.col(k) = (perturbed.residual - F) / h;
    }
    return J;
  }

  /// Newton corrector at fixed t. `J` on entry (if sized) is a Jacobian
  /// from nearby (the predictor's); it is carried on by Broyden's rank-one
  /// update while the residual falls fast, else recomputed by differences;
  /// with a fresh Jacobian, a backtracking line search on |F|. On exit `J`
  /// is the difference Jacobian at the returned point.
  bool correct(Eigen::VectorXd& z, double t, Eigen::MatrixXd& J, int& iterations) const {
    Eigen::VectorXd F = residual(z, t);
    bool fresh = false;
    if (J.rows() != F.size() || J.cols() != z.size()) {
      J = jacobian(z, t, F);
      fresh = true;
    }
    for (int it = 0; it < options_.max_newton_iterations; ++it) {
      if (!F.allFinite()) return false;
      if (F.lpNorm<Eigen::Infinity>() < options_.newton_tol) {
        if (!fresh) J = jacobian(z, t, F);
        return true;
      }
      const Eigen::VectorXd dz = J.fullPivLu().solve(-F);
      if (!dz.allFinite()) return false;
      double step = 1.0;
      Eigen::VectorXd z_trial, F_trial;
      bool accepted = false;
      for (int halving = 0; halving < (fresh ? 12 : 1); ++halving, step *= 0.5) {
        z_trial = z + step * dz;
        try {
          F_trial = residual(z_trial, t);
        } catch (const std::runtime_error&) {
          continue;  // non-finite shooting: shorten the step
        }
        if (F_trial.allFinite() && F_trial.norm() < F.norm()) {
          accepted = true;
          break;
        }
      }
      if (!accepted) {
        if (fresh) return false;
        J = jacobian(z, t, F);  // the carried Jacobian misled: start afresh
        fresh = true;
        continue;
      }
      const Eigen::VectorXd dz_taken = z_trial - z;
      const bool slow = F_trial.norm() > 0.25 * F.norm();
      z = z_trial;
      if (slow) {
        F = F_trial;
        J = jacobian(z, t, F);
        fresh = true;
      } else {
        // Broyden: J ← J + (ΔF − J Δz) Δzᵀ / (Δzᵀ Δz)
        J += ((F_trial - F) - J * dz_taken) * dz_taken.transpose() / dz_taken.squaredNorm();
        F = F_trial;
        fresh = false;
      }
      ++iterations;
    }
    return false;
  }

  /// From a converged (z, t0) with its Jacobian J, to t1: tangent predictor
  /// dz/dt = −J⁻¹ ∂F/∂t, then the corrector; on failure, two half steps.
  bool advance(Eigen::VectorXd& z, Eigen::MatrixXd& J, double t0, double t1, int depth, ReferenceResult& out,
               int& determinant_sign) const {
    const double dt = 1e-6;
    const Eigen::VectorXd F0 = residual(z, t0);
    const Eigen::VectorXd Ft = (residual(z, t0 + dt) - F0) / dt;
    Eigen::VectorXd z_new = z + (t1 - t0) * J.fullPivLu().solve(-Ft);
    Eigen::MatrixXd J_new = J;
    bool ok = z_new.allFinite();
    if (ok) {
      try {
        ok = correct(z_new, t1, J_new, out.newton_iterations);
      } catch (const std::runtime_error&) {
        ok = false;
      }
    }
    if (!ok) {
      if (depth >= options_.max_step_halvings) return false;
      const double t_mid = 0.5 * (t0 + t1);
      return advance(z, J, t0, t_mid, depth + 1, out, determinant_sign) &&
             advance(z, J, t_mid, t1, depth + 1, out, determinant_sign);
    }
    ++out.path_steps_taken;
    const int sign = J_new.partialPivLu().determinant() >= 0.0 ? 1 : -1;
    if (sign != determinant_sign) out.jacobian_sign_change_t.push_back(t1);
    determinant_sign = sign;
    z = z_new;
    J = J_new;
    return true;
  }

  const SystemState& lastState() const { return state_; }

 private:
  const WorldFrameSystem& system_;
  const ReferenceOptions& options_;
  mutable SystemState state_;
};

}  // namespace

// ------------------------------------------------------------- public API

ReferenceResult solveReference(const CaseSpec& spec, const ReferenceOptions& options) {
  const WorldFrameSystem system(spec, options);
  PathFollower path(system, options);
  ReferenceResult out;
  const int n = system.unknownCount();
  // t = 0: the free, unloaded system.
  Eigen::VectorXd z = system.startUnknowns().cwiseQuotient(system.unknownScale());
  bool ok = true;
  if (options.initial_unknowns.size() > 0) {
    if (options.initial_unknowns.size() != n)
      throw std::invalid_argument("solveReference: initial_unknowns needs " + std::to_string(n) + " values");
    z = options.initial_unknowns.cwiseQuotient(system.unknownScale());
    Eigen::MatrixXd J;
    try {
      ok = path.correct(z, 1.0, J, out.newton_iterations);
    } catch (const std::runtime_error&) {
      ok = false;  // the guess made a rod blow up
      z = options.initial_unknowns.cwiseQuotient(system.unknownScale());
    }
  } else if (n > 0) {
    Eigen::MatrixXd J = path.jacobian(z, 0.0, path.residual(z, 0.0));
    int determinant_sign = J.partialPivLu().determinant() >= 0.0 ? 1 : -1;
    const int steps = std::max(1, options.path_steps);
    for (int k = 1; k <= steps && ok; ++k)
      ok = path.advance(z, J, double(k - 1) / steps, double(k) / steps, 0, out, determinant_sign);
  }
  if (ok && n > 0) {
    // Polish at t = 1: a few full Newton steps down to the integrator's floor.
    Eigen::VectorXd F = path.residual(z, 1.0);
    for (int polish = 0; polish < 3; ++polish) {
      const Eigen::VectorXd z_trial = z + path.jacobian(z, 1.0, F).fullPivLu().solve(-F);
      const Eigen::VectorXd F_trial = path.residual(z_trial, 1.0);
      if (!F_trial.allFinite() || F_trial.norm() >= F.norm()) break;
      z = z_trial;
      F = F_trial;
      ++out.newton_iterations;
    }
  }

  const Eigen::VectorXd F = path.residual(z, 1.0);
  const SystemState& state = path.lastState();
  out.max_residual = n > 0 ? F.lpNorm<Eigen::Infinity>() : 0.0;
  out.converged = ok && out.max_residual < std::max(options.newton_tol, 1e-9);
  out.unknowns = system.unknownScale().cwiseProduct(z);
  const int robots = system.robotCount();
  for (int i = 0; i < robots; ++i) {
    out.tip_position_mm.push_back(state.segment_end[i].back().position);
    out.tip_rotation.push_back(state.segment_end[i].back().rotation);
    out.base_force_n.push_back(out.unknowns.segment<3>(6 * i));
    out.base_moment_nmm.push_back(out.unknowns.segment<3>(6 * i + 3));
  }
  for (int c = 0; c < system.couplingCount(); ++c) {
    out.coupling_force_n.push_back(out.unknowns.segment<3>(6 * (robots + c)));
    out.coupling_moment_nmm.push_back(out.unknowns.segment<3>(6 * (robots + c) + 3));
  }
  for (std::size_t o = 0; o < state.object.size(); ++o) {
    out.object_position_mm.push_back(state.object[o].position);
    out.object_rotation.push_back(state.object[o].rotation);
    out.object_free_pose.push_back(system.objectIsFree(static_cast<int>(o)));
    out.object_start_rotation.push_back(system.objectStartRotation(static_cast<int>(o)));
  }
  out.max_position_gap_mm = state.max_position_gap_mm;
  out.max_orientation_gap_rad = state.max_orientation_gap_rad;
  out.elastic_energy_nmm = state.elastic_energy_nmm;
  return out;
}

int referenceUnknownCount(const CaseSpec& spec) { return WorldFrameSystem(spec, {}).unknownCount(); }

ReferenceEvaluation evaluateReference(const CaseSpec& spec, const Eigen::VectorXd& unknowns, double t,
                                      const ReferenceOptions& options) {
  const WorldFrameSystem system(spec, options);
  if (unknowns.size() != system.unknownCount())
    throw std::invalid_argument("evaluateReference: expected " + std::to_string(system.unknownCount()) +
                                " unknowns");
  SystemState state;
  system.evaluate(unknowns, t, state);
  ReferenceEvaluation out;
  for (const std::vector<PointPose>& ends : state.segment_end) {
    out.tip_position_mm.push_back(ends.back().position);
    out.tip_rotation.push_back(ends.back().rotation);
  }
  for (const PointPose& p : state.object) {
    out.object_position_mm.push_back(p.position);
    out.object_rotation.push_back(p.rotation);
  }
  out.residual = state.residual;
  out.elastic_energy_nmm = state.elastic_energy_nmm;
  return out;
}

std::vector<ReferenceShapeSample> sampleReferenceShape(const CaseSpec& spec, const Eigen::VectorXd& unknowns,
                                                       int robot, const std::vector<double>& s_mm,
                                                       const ReferenceOptions& options) {
  const WorldFrameSystem system(spec, options);
  if (unknowns.size() != system.unknownCount())
    throw std::invalid_argument("sampleReferenceShape: wrong number of unknowns");
  return system.sample(unknowns, 1.0, robot, s_mm);
}

}  // namespace ccr::reference
