// One coupling's contribution to assembleLoads(): its transfer and the
// wrenches on both ends (couplingLoads, the one place of that computation),
// and the Jacobian lanes' cache of it for systems of three or more couplings
// (Workspace::Impl::coupling_loads): a lane moves one coupling's unknowns,
// and the others' transfers are the last call's.
#include <cstring>

#include "solver/solver_impl.hpp"

namespace ccr {

/// One coupling's transfer (prescribed pose of b in a's frame) and the
/// wrenches on b (its frame) and on a (a's frame) from its unknowns xb, with
/// a fraction `open` of its free gaps still open (docs/model.md, "The assembly path").
void Workspace::Impl::couplingLoads(int c, const Vec6& xb, double open, Mat3& R_ab_out, Vec3& r_ab_out,
                                    Vec6& on_b, Vec6& on_a) const {
  const Coupling& cp = system->couplings()[c];
  const double L = scales.length_mm;
  Vec3 N = xb.head<3>(), M = xb.tail<3>();
  Mat3 R_ab = cp.R_rel;
  if (cp.kind == CouplingKind::kAxialRevolute) {
    // (R_a R_rel)^T R_b = Rz(axial angle) * exp(swing), swing normal to
    // e3: the swing is the gap that closes, the axial angle is free (an
    // unknown, in the slot of the axial moment, which is zero).
    const double axial_angle = M.z();
    if (open != 0.0 && revolute_split == RevoluteSplit::kLogHead) {
      // The alternate path: log((R_a R_rel)^T R_b) = ((1 - t) g_x, (1 - t) g_y, axial angle).
      const Vec3& g = gap_orientation_free[c];
      R_ab = cp.R_rel * so3Exp(Vec3(open * g.x(), open * g.y(), axial_angle));
    } else {
      R_ab = cp.R_rel * rotZ(axial_angle);
      if (open != 0.0) R_ab = R_ab * open_rotation[c];
    }
    M.z() = 0.0;  // the joint transmits no moment about the shared axis
  } else if (cp.kind == CouplingKind::kSpherical) {
    // (R_a R_rel)^T R_b = exp(phi), phi free (an unknown, in the slots of
    // the moment, which is zero); no rotation gap closes along the path.
    R_ab = cp.R_rel * so3Exp(M);
    M.setZero();  // the joint transmits no moment: its pivot is point b
  } else if (open != 0.0) {
    R_ab = cp.R_rel * open_rotation[c];
  }
  Vec3 r_ab = cp.offset_mm / L - open * gap_position_free[c];
  // A joint holding a free object gives way along the path like a spring of
  // compliance (1 - t) c under the force on b (R_ab N in a's frame):
  // a straight inextensible leg closing a gap along its axis has no
  // stiffness there of its own, and the start would be singular.
  if (open != 0.0 && cp.holds_free_object) r_ab -= (open * joint_compliance) * (R_ab * N);
  R_ab_out = R_ab;
  r_ab_out = r_ab;
  on_b = wrench(N, M);
  const Vec3 F_a = -(R_ab * N);
  on_a = wrench(F_a, -(R_ab * M) + r_ab.cross(F_a));
}

/// assembleLoads()'s step for coupling c with the cache of coupling_loads:
/// the last transfer again if its inputs are the same bit for bit.
void Workspace::Impl::assembleCouplingCached(int c, const Vec6& xb, double open) {
  const Coupling& cp = system->couplings()[c];
  CouplingLoads& k = coupling_loads[c];
  double key[CouplingLoads::kKey];
  std::memcpy(key, xb.data(), sizeof(double) * 6);
  key[6] = open;
  key[7] = scales.length_mm;
  key[8] = joint_compliance;
  key[9] = static_cast<double>(revolute_split);
  std::memcpy(key + 10, gap_position_free[c].data(), sizeof(double) * 3);
  std::memcpy(key + 13, gap_orientation_free[c].data(), sizeof(double) * 3);
  if (!(k.valid && std::memcmp(k.key, key, sizeof key) == 0 &&
        std::memcmp(k.open_rotation.data(), open_rotation[c].data(), sizeof(double) * 9) == 0)) {
    std::memcpy(k.key, key, sizeof key);
    k.open_rotation = open_rotation[c];
    k.valid = true;
    couplingLoads(c, xb, open, k.R_ab, k.r_ab, k.on_b, k.on_a);
  }
  transfer_R[c] = k.R_ab;
  transfer_r[c] = k.r_ab;
  wrench_on_b[c] = k.on_b;
  addJump(cp.b, wrench_on_b[c]);
  if (cp.a.isObject())
    object_wrench[cp.a.object] += k.on_a;
  else
    addJump(cp.a, k.on_a);
}

}  // namespace ccr
