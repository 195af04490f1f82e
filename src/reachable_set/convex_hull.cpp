// The volume of the convex hull of a point set (convexHullVolume in
// reachable_set.hpp): Quickhull from a first tetrahedron of well separated
// points, the hull a set of triangles linked to their neighbours.
#include <algorithm>
#include <cmath>
#include <unordered_map>
#include <vector>

#include "ccr/reachable_set.hpp"

namespace ccr {

namespace {

/// Four well separated points of `points` (indices): the leftmost, the one
/// farthest from it, the one farthest from their line and the one farthest
/// from the plane of the three. false when the points lie within `eps` of
/// a point, line or plane (the hull has no volume).
bool firstTetrahedron(const std::vector<Vec3>& points, double eps, int (&tetra)[4]) {
  const int n = static_cast<int>(points.size());
  int i0 = 0;
  for (int i = 1; i < n; ++i)
    if (points[i].x() < points[i0].x()) i0 = i;
  int i1 = i0;
  double best = 0.0;
  for (int i = 0; i < n; ++i)
    if (double d = (points[i] - points[i0]).norm(); d > best) best = d, i1 = i;
  if (best <= eps) return false;
  const Vec3 axis = (points[i1] - points[i0]).normalized();
  int i2 = i0;
  best = 0.0;
  for (int i = 0; i < n; ++i) {
    const Vec3 w = points[i] - points[i0];
    if (double d = (w - axis * axis.dot(w)).norm(); d > best) best = d, i2 = i;
  }
  if (best <= eps) return false;
  const Vec3 plane_normal = (points[i1] - points[i0]).cross(points[i2] - points[i0]).normalized();
  int i3 = i0;
  best = 0.0;
  for (int i = 0; i < n; ++i)
    if (double d = std::abs(plane_normal.dot(points[i] - points[i0])); d > best) best = d, i3 = i;
  if (best <= eps) return false;
  tetra[0] = i0, tetra[1] = i1, tetra[2] = i2, tetra[3] = i3;
  return true;
}

/// Quickhull: faces with neighbour links; each point outside the hull sits
/// in the outside set of one face it lies above. Faces replaced by a new
/// apex stay in the list, dead, so that indices stay valid.
class Quickhull {
 public:
  /// The hull of the tetrahedron's four points, every other point in the
  /// outside set of a face it lies more than eps above.
  Quickhull(const std::vector<Vec3>& points, double eps, const int (&tetra)[4])
      : points_(points),
        eps_(eps),
        inner_(0.25 * (points[tetra[0]] + points[tetra[1]] + points[tetra[2]] + points[tetra[3]])) {
    linkTetrahedron(tetra);
    const int n = static_cast<int>(points_.size());
    for (int p = 0; p < n; ++p) {
      if (p == tetra[0] || p == tetra[1] || p == tetra[2] || p == tetra[3]) continue;
      for (Face& f : faces_)
        if (height(f, p) > eps_) {
          f.outside.push_back(p);
          break;
        }
    }
  }

  /// Adds the farthest outside point of a face with any, until no point
  /// lies outside.
  void grow() {
    std::vector<int> pending = {0, 1, 2, 3};
    while (!pending.empty()) {
      const int fi = pending.back();
      pending.pop_back();
      if (!faces_[fi].alive || faces_[fi].outside.empty()) continue;
      const int apex = farthestOutside(faces_[fi]);
      findVisible(fi, apex);
      const int first_new = static_cast<int>(faces_.size());
      replaceVisible(apex);
      for (int f = first_new; f < static_cast<int>(faces_.size()); ++f) pending.push_back(f);
    }
  }

  /// The volume of the live faces: the sum of the tetrahedra they make with
  /// the inner point.
  double volume() const {
    double volume = 0.0;
    for (const Face& f : faces_) {
      if (!f.alive) continue;
      const Vec3 a = points_[f.v[0]] - inner_, b = points_[f.v[1]] - inner_, c = points_[f.v[2]] - inner_;
      volume += a.dot(b.cross(c)) / 6.0;
    }
    return std::abs(volume);
  }

 private:
  struct Face {
    int v[3];
    int neighbour[3];  // across edge v[e] -> v[e+1]
    Vec3 normal;
    double offset;
    bool alive;
    int visited;
    std::vector<int> outside;
  };
  struct HorizonEdge {
    int a, b, beyond;
  };

  Face makeFace(int a, int b, int c) const {
    Face f;
    f.v[0] = a, f.v[1] = b, f.v[2] = c;
    f.neighbour[0] = f.neighbour[1] = f.neighbour[2] = -1;
    f.normal = (points_[b] - points_[a]).cross(points_[c] - points_[a]);
    const double len = f.normal.norm();
    f.normal = len > 0.0 ? Vec3(f.normal / len) : Vec3::Zero();
    f.offset = f.normal.dot(points_[a]);
    f.alive = true;
    f.visited = -1;
    return f;
  }

  double height(const Face& f, int p) const { return f.normal.dot(points_[p]) - f.offset; }

  /// The tetrahedron's four faces, wound outward (away from the inner
  /// point), each linked to the three it shares an edge with.
  void linkTetrahedron(const int (&tetra)[4]) {
    const int i0 = tetra[0], i1 = tetra[1], i2 = tetra[2], i3 = tetra[3];
    const int corners[4][3] = {{i0, i1, i2}, {i0, i1, i3}, {i0, i2, i3}, {i1, i2, i3}};
    for (const auto& t : corners) {
      Face f = makeFace(t[0], t[1], t[2]);
      if (f.normal.dot(inner_) - f.offset > 0.0) f = makeFace(t[0], t[2], t[1]);  // outward
      faces_.push_back(std::move(f));
    }
    for (int f = 0; f < 4; ++f)
      for (int e = 0; e < 3; ++e)
        for (int g = 0; g < 4; ++g)
          for (int k = 0; k < 3; ++k)
            if (g != f && faces_[g].v[k] == faces_[f].v[(e + 1) % 3] &&
                faces_[g].v[(k + 1) % 3] == faces_[f].v[e])
              faces_[f].neighbour[e] = g;
  }

  /// The point of f's outside set highest above it (the first on a tie).
  int farthestOutside(const Face& f) const {
    int apex = f.outside.front();
    double far = -1.0;
    for (int p : f.outside)
      if (double h = height(f, p); h > far) far = h, apex = p;
    return apex;
  }

  /// The faces the apex sees (visible_), by a search over neighbours from
  /// fi; the edges to faces it does not see form the horizon (horizon_).
  void findVisible(int fi, int apex) {
    ++round_;
    visible_.clear();
    horizon_.clear();
    stack_.assign(1, fi);
    faces_[fi].visited = round_;
    while (!stack_.empty()) {
      const int f = stack_.back();
      stack_.pop_back();
      visible_.push_back(f);
      for (int e = 0; e < 3; ++e) {
        const int g = faces_[f].neighbour[e];
        if (faces_[g].visited == round_) continue;
        if (height(faces_[g], apex) > eps_) {
          faces_[g].visited = round_;
          stack_.push_back(g);
        } else {
          horizon_.push_back({faces_[f].v[e], faces_[f].v[(e + 1) % 3], g});
        }
      }
    }
    // A face reached twice through different edges is still one visible face:
    // drop horizon edges whose far side turned out visible after all.
    horizon_.erase(std::remove_if(horizon_.begin(), horizon_.end(),
                                  [&](const HorizonEdge& h) { return faces_[h.beyond].visited == round_; }),
                   horizon_.end());
  }

  /// Kills the visible faces and joins every horizon edge to the apex by a
  /// new face, linked to its neighbours; the visible faces' outside points
  /// (but the apex) go to a new face they lie above, if any.
  void replaceVisible(int apex) {
    orphans_.clear();
    for (int f : visible_) {
      faces_[f].alive = false;
      for (int p : faces_[f].outside)
        if (p != apex) orphans_.push_back(p);
      std::vector<int>().swap(faces_[f].outside);
    }
    const int first_new = static_cast<int>(faces_.size());
    std::unordered_map<int, int> starting_at, ending_at;
    for (const HorizonEdge& h : horizon_) {
      const int id = static_cast<int>(faces_.size());
      Face nf = makeFace(h.a, h.b, apex);  // keeps the outward winding of the removed face
      nf.neighbour[0] = h.beyond;
      Face& beyond = faces_[h.beyond];
      for (int k = 0; k < 3; ++k)
        if (beyond.v[k] == h.b && beyond.v[(k + 1) % 3] == h.a) beyond.neighbour[k] = id;
      starting_at[h.a] = id;
      ending_at[h.b] = id;
      faces_.push_back(std::move(nf));
    }
    for (int id = first_new; id < static_cast<int>(faces_.size()); ++id) {
      Face& f = faces_[id];
      f.neighbour[1] = starting_at[f.v[1]];  // edge b -> apex: the face whose horizon edge starts at b
      f.neighbour[2] = ending_at[f.v[0]];    // edge apex -> a: the face whose horizon edge ends at a
    }
    for (int p : orphans_)
      for (int f = first_new; f < static_cast<int>(faces_.size()); ++f)
        if (height(faces_[f], p) > eps_) {
          faces_[f].outside.push_back(p);
          break;
        }
  }

  const std::vector<Vec3>& points_;
  const double eps_;
  const Vec3 inner_;  ///< inside the first tetrahedron, hence inside every hull after it
  std::vector<Face> faces_;
  // Buffers of one apex's step, kept across steps.
  std::vector<int> visible_, stack_, orphans_;
  std::vector<HorizonEdge> horizon_;
  int round_ = 0;  ///< the step's mark in Face::visited
};

}  // namespace

double convexHullVolume(const std::vector<Vec3>& points) {
  const int n = static_cast<int>(points.size());
  if (n < 4) return 0.0;
  Vec3 lo = points[0], hi = points[0];
  for (const Vec3& p : points) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const double size = (hi - lo).norm();
  if (!(size > 0.0) || !std::isfinite(size)) return 0.0;
  const double eps = 1e-9 * size;
  int tetra[4];
  if (!firstTetrahedron(points, eps, tetra)) return 0.0;
  Quickhull hull(points, eps, tetra);
  hull.grow();
  return hull.volume();
}

}  // namespace ccr
