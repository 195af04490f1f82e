#include "ccr/system.hpp"

#include <algorithm>
#include <cmath>

#include "ccr/validate.hpp"

namespace ccr {

namespace {

/// The case's names of robots, segment ends and objects to the System's
/// indices (the case is validated: every name exists).
class PointResolver {
 public:
  explicit PointResolver(const CaseSpec& spec) : spec_(spec) {}

  PointRef operator()(const PointSpec& p) const {
    PointRef ref;
    if (p.isObject()) {
      ref.object = objectIndex(p.object);
    } else {
      ref.robot = robotIndex(p.robot);
      ref.segment = resolveSegmentEnd(spec_.robots[ref.robot], p.segment_end);
    }
    return ref;
  }

 private:
  int robotIndex(const std::string& name) const {
    for (size_t i = 0; i < spec_.robots.size(); ++i)
      if (spec_.robots[i].name == name) return static_cast<int>(i);
    return -1;
  }
  int objectIndex(const std::string& name) const {
    for (size_t i = 0; i < spec_.objects.size(); ++i)
      if (spec_.objects[i].name == name) return static_cast<int>(i);
    return -1;
  }

  const CaseSpec& spec_;
};

/// The SND rigidity scale: the mean bending rigidity over every segment of
/// every robot, summed in case order.
struct RigidityMean {
  double sum = 0.0;
  int count = 0;
};

Segment buildSegment(const SegmentSpec& ss) {
  Segment seg;
  seg.name = ss.name;
  seg.length_mm = ss.length_mm;
  seg.stiffness_nmm2 = Vec3(ss.ei1_nmm2, ss.ei2_nmm2, ss.gj_nmm2);
  seg.precurvature_per_mm = ss.precurvature_per_mm;
  seg.steerable = ss.steerable;
  seg.outer_diameter_mm = ss.outer_diameter_mm.value_or(0.0);
  if (ss.ea_n && ss.ga_n) {  // validated: both or neither
    seg.extensible = true;
    seg.shear_stiffness_n = Vec3(*ss.ga_n, *ss.ga_n, *ss.ea_n);
  }
  return seg;
}

/// One robot of the case; adds its segments to `rigidity` and returns its
/// full length (every segment) in `full_length`.
Robot buildRobot(const RobotSpec& rs, RigidityMean& rigidity, double& full_length) {
  Robot robot;
  robot.name = rs.name;
  robot.base.R = rs.base.orientation.normalized().toRotationMatrix();
  robot.base.p = rs.base.position_mm;
  full_length = 0.0;
  double steerable_length = 0.0;
  for (size_t j = 0; j < rs.segments.size(); ++j) {
    const SegmentSpec& ss = rs.segments[j];
    if (ss.steerable && steerable_length == 0.0) steerable_length = ss.length_mm;
    full_length += ss.length_mm;
    if (j > 0) robot.distal_length_mm += ss.length_mm;
    rigidity.sum += 0.5 * (ss.ei1_nmm2 + ss.ei2_nmm2);
    ++rigidity.count;
    robot.segments.push_back(buildSegment(ss));
  }
  robot.nominal_actuation = rs.actuation;
  robot.knob_gain = rs.knob_gain;
  robot.knob_offset_per_mm = rs.knob_offset_per_mm;
  robot.insertion_offset_mm = rs.insertion_offset_mm;
  robot.rotation_offset_rad = rs.rotation_offset_rad;
  // Contract defaults: [0, first segment] (commanded: shifted by the
  // insertion offset, so that the model's insertion stays on the shaft),
  // [-pi, pi], [-pi/L, pi/L] (L: steerable part). The first needs the
  // segments above.
  robot.limits.insertion_mm = rs.limits.insertion_mm.value_or(robot.commandedInsertionRange_mm());
  robot.limits.rotation_rad = rs.limits.rotation_rad.value_or(Range{-M_PI, M_PI});
  const double kappa_max = steerable_length > 0.0 ? M_PI / steerable_length : 0.0;
  robot.limits.curvature_per_mm = rs.limits.curvature_per_mm.value_or(Range{-kappa_max, kappa_max});
  return robot;
}

/// The case's couplings; registers each with the object it holds (a), and
/// picks for each object whether its pose is free or its first coupling
/// defines it.
std::vector<Coupling> buildCouplings(const CaseSpec& spec, const PointResolver& resolve,
                                     const SystemOptions& options, std::vector<Object>& objects) {
  // How many couplings hold each object: a platform held by three or more
  // takes the free pose even when its first coupling is a WELD (below).
  std::vector<int> holders(objects.size(), 0);
  for (const CouplingSpec& cs : spec.couplings) {
    const PointRef a = resolve(cs.a);
    if (a.isObject()) ++holders[a.object];
  }
  std::vector<Coupling> couplings;
  for (size_t c = 0; c < spec.couplings.size(); ++c) {
    const CouplingSpec& cs = spec.couplings[c];
    Coupling coupling;
    coupling.kind = cs.kind;
    coupling.a = resolve(cs.a);
    coupling.b = resolve(cs.b);
    coupling.offset_mm = cs.offset_mm;
    coupling.R_rel = cs.relative_orientation.normalized().toRotationMatrix();
    if (coupling.a.isObject()) {
      Object& object = objects[coupling.a.object];
      if (object.couplings.empty()) {
        // The fast path: a first WELD fixes the object's frame to point b.
        // Not for a platform of three or more legs: its rigid path closes
        // the other legs' gaps with no path compliance, where straight
        // inextensible legs in line with their gaps start it singular (the
        // peer's Stewart-Gough platform with its first joint a WELD: 1592
        // iterations, 7.8 s and a fold followed; with the free pose a
        // regular path of a few steps to the same equilibrium).
        if (options.weld_fast_path && coupling.kind == CouplingKind::kWeld &&
            holders[coupling.a.object] <= 2) {
          object.defining_coupling = static_cast<int>(c);
          coupling.defines_object = true;
        } else {
          object.free_pose = true;
        }
      }
      object.couplings.push_back(static_cast<int>(c));
      coupling.holds_free_object = object.free_pose;
    }
    couplings.push_back(coupling);
  }
  return couplings;
}

/// The case's loads, the WORLD ones at one point merged into one.
std::vector<Load> buildLoads(const CaseSpec& spec, const PointResolver& resolve) {
  std::vector<Load> loads;
  for (const LoadSpec& ls : spec.loads) {
    Load load;
    load.at = resolve(ls.at);
    load.point_mm = ls.point_mm;
    load.force_n = ls.force_n;
    load.moment_nmm = ls.moment_nmm;
    load.frame = ls.frame;
    // The WORLD loads on one robot point, or on one object, add up to one
    // WORLD load there: merged, they need one block of unknowns instead of
    // one each (256 loads would otherwise be 1536 unknowns and a dense solve
    // of a minute). On an object they act about its origin, their moments
    // about it through lever_nmm.
    if (load.frame == LoadFrame::kWorld) {
      if (load.at.isObject()) {
        load.lever_nmm = load.force_n * load.point_mm.transpose();
        load.point_mm.setZero();
      }
      auto same_point = [&](const Load& other) {
        return other.frame == LoadFrame::kWorld && other.at.robot == load.at.robot &&
               other.at.segment == load.at.segment && other.at.object == load.at.object;
      };
      auto merged = std::find_if(loads.begin(), loads.end(), same_point);
      if (merged != loads.end()) {
        merged->force_n += load.force_n;
        merged->moment_nmm += load.moment_nmm;
        merged->lever_nmm += load.lever_nmm;
        continue;
      }
    }
    loads.push_back(load);
  }
  return loads;
}

/// The layout of the solver's unknowns: 6 for each coupling that does not
/// define its object, then for each free object pose, then for each WORLD
/// load.
std::vector<UnknownBlock> layOutUnknowns(const std::vector<Coupling>& couplings,
                                         const std::vector<Object>& objects, const std::vector<Load>& loads) {
  std::vector<UnknownBlock> blocks;
  int offset = 0;
  for (size_t c = 0; c < couplings.size(); ++c) {
    if (couplings[c].defines_object) continue;
    blocks.push_back({UnknownBlock::kCoupling, static_cast<int>(c), offset});
    offset += 6;
  }
  for (size_t o = 0; o < objects.size(); ++o) {
    if (!objects[o].free_pose) continue;
    blocks.push_back({UnknownBlock::kObjectPose, static_cast<int>(o), offset});
    offset += 6;
  }
  for (size_t l = 0; l < loads.size(); ++l) {
    if (loads[l].frame != LoadFrame::kWorld) continue;
    blocks.push_back({UnknownBlock::kWorldLoad, static_cast<int>(l), offset});
    offset += 6;
  }
  return blocks;
}

}  // namespace

System System::build(const CaseSpec& spec, const SystemOptions& options) {
  if (auto error = validateCase(spec)) throw InvalidInput(*error);
  if (!(options.path_joint_compliance >= 0.0 && std::isfinite(options.path_joint_compliance)))
    throw InvalidInput(FieldError{"path_joint_compliance", "must be finite and >= 0"});
  System sys;
  const PointResolver resolve(spec);
  RigidityMean rigidity;
  for (const RobotSpec& rs : spec.robots) {
    double full_length = 0.0;
    sys.robots_.push_back(buildRobot(rs, rigidity, full_length));
    sys.max_robot_length_mm_ = std::max(sys.max_robot_length_mm_, full_length);
  }
  sys.snd_rigidity_nmm2_ = rigidity.sum / static_cast<double>(rigidity.count);
  sys.path_joint_compliance_ = options.path_joint_compliance;
  for (const ObjectSpec& os : spec.objects) sys.objects_.push_back(Object{os.name, -1, {}});
  sys.couplings_ = buildCouplings(spec, resolve, options, sys.objects_);
  sys.loads_ = buildLoads(spec, resolve);
  sys.blocks_ = layOutUnknowns(sys.couplings_, sys.objects_, sys.loads_);
  return sys;
}

double System::sndLengthScale_mm(const std::vector<Actuation>& q) const {
  double sum = 0.0;
  for (size_t i = 0; i < robots_.size(); ++i)
    sum += std::max(robots_[i].modelInsertion_mm(q[i].insertion_mm) + robots_[i].distal_length_mm, 1.0);
  return sum / static_cast<double>(robots_.size());
}

std::vector<Actuation> System::nominalActuation() const {
  std::vector<Actuation> q;
  q.reserve(robots_.size());
  for (const Robot& r : robots_) q.push_back(r.nominal_actuation);
  return q;
}

std::optional<FieldError> System::checkActuation(const std::vector<Actuation>& q) const {
  if (q.size() != robots_.size())
    return FieldError{"actuation", "expected " + std::to_string(robots_.size()) +
                                       " entries (one per robot), got " + std::to_string(q.size())};
  for (size_t i = 0; i < q.size(); ++i) {
    const std::string path = "robots[" + std::to_string(i) + "].actuation.";
    const double first_length = robots_[i].segments.front().length_mm;
    const double offset = robots_[i].insertion_offset_mm;
    auto number = [](double v) {
      char text[64];
      std::snprintf(text, sizeof text, "%g", v);
      return std::string(text);
    };
    if (!std::isfinite(q[i].insertion_mm)) return FieldError{path + "insertion_mm", "must be finite"};
    if (!std::isfinite(q[i].rotation_rad)) return FieldError{path + "rotation_rad", "must be finite"};
    if (!std::isfinite(q[i].curvature_per_mm)) return FieldError{path + "curvature_per_mm", "must be finite"};
    if (q[i].curvature_per_mm != 0.0 && std::none_of(robots_[i].segments.begin(), robots_[i].segments.end(),
                                                     [](const Segment& s) { return s.steerable; }))
      return FieldError{path + "curvature_per_mm", number(q[i].curvature_per_mm) +
                                                       " is not 0, but the robot has no steerable "
                                                       "segment for the knob to bend"};
    // The model's insertion (commanded + the robot's insertion offset) must
    // lie on the shaft; with no offset the bounds are the commanded ones.
    const std::string shifted = offset == 0.0 ? "" : " (+ insertion_offset_mm " + number(offset) + ")";
    const double model_mm = q[i].insertion_mm + offset;
    if (model_mm < 0.0)
      return FieldError{path + "insertion_mm", number(q[i].insertion_mm) + shifted + " is below 0"};
    if (model_mm > first_length)
      return FieldError{path + "insertion_mm", number(q[i].insertion_mm) + shifted +
                                                   " is above the first segment's length " +
                                                   number(first_length)};
  }
  return std::nullopt;
}

int System::robotIndex(const std::string& name) const {
  for (size_t i = 0; i < robots_.size(); ++i)
    if (robots_[i].name == name) return static_cast<int>(i);
  return -1;
}

int System::objectIndex(const std::string& name) const {
  for (size_t i = 0; i < objects_.size(); ++i)
    if (objects_[i].name == name) return static_cast<int>(i);
  return -1;
}

}  // namespace ccr
