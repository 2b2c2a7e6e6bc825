// bench/fuzz/families.cpp: the problem families and the starts. Every problem is built so that
// what the harness checks is known by construction, never by running cmc:
//  - convex families choose the optimum x* first, then constraints through it and a target
//    t = x* - W^-2 (sum mu_i grad g_i + sum nu_j grad h_j) with mu >= 0, so that x* satisfies
//    the KKT conditions of a strictly convex problem and is its unique minimizer;
//  - circle families enumerate the local minima of the cost along the circle (1-D);
//  - empty families are inconsistent by a margin far above the feasibility tolerances.
#include <algorithm>
#include <cmath>
#include <limits>
#include <cstdio>
#include <functional>
#include <string>

#include "fuzz.hpp"

namespace fuzz {
namespace {

using Vec = std::vector<double>;

double Dot(const Vec& a, const Vec& b) {
  double s = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}
double Norm(const Vec& a) { return std::sqrt(Dot(a, a)); }
Vec Axpy(const Vec& a, double s, const Vec& b) {  // a + s b
  Vec r = a;
  for (std::size_t i = 0; i < a.size(); ++i) r[i] += s * b[i];
  return r;
}
Vec Scaled(const Vec& a, double s) {
  Vec r = a;
  for (double& v : r) v *= s;
  return r;
}
Vec RandomNormal(Rng& rng, int n, double sigma = 1.0) {
  Vec v(n);
  for (double& x : v) x = sigma * rng.Normal();
  return v;
}
Vec RandomUnit(Rng& rng, int n) {
  Vec v = RandomNormal(rng, n);
  const double s = Norm(v);
  return s > 1e-3 ? Scaled(v, 1.0 / s) : RandomUnit(rng, n);
}
Vec Unit(int n, int k) {
  Vec e(n, 0.0);
  e[k] = 1.0;
  return e;
}

// Modified Gram-Schmidt: an orthonormal basis of the span of `rows`.
std::vector<Vec> Orthonormal(const std::vector<Vec>& rows) {
  std::vector<Vec> q;
  for (const Vec& r : rows) {
    Vec v = r;
    for (const Vec& b : q) v = Axpy(v, -Dot(v, b), b);
    const double s = Norm(v);
    if (s > 1e-10 * std::max(1.0, Norm(r))) q.push_back(Scaled(v, 1.0 / s));
  }
  return q;
}
Vec ProjectOut(const std::vector<Vec>& onb, Vec v) {
  for (const Vec& b : onb) v = Axpy(v, -Dot(v, b), b);
  return v;
}

// ---- rows ----
Row Affine(const Vec& a, double c) {
  Row r;
  r.a = a;
  r.c = c;
  return r;
}
Row Quadratic(const Vec& Q, const Vec& a, double c) {
  Row r = Affine(a, c);
  r.Q = Q;
  return r;
}
// |x - center|^2 - R^2
Row SphereRow(const Vec& center, double R) {
  const int n = static_cast<int>(center.size());
  Vec Q(n * n, 0.0);
  for (int i = 0; i < n; ++i) Q[i * n + i] = 2.0;
  return Quadratic(Q, Scaled(center, -2.0), Dot(center, center) - R * R);
}
Row Negated(Row r) {
  for (double& q : r.Q) q = -q;
  for (double& a : r.a) a = -a;
  r.c = -r.c;
  return r;
}
// 1 - (x - c)^T diag(p) (x - c): the inside of an ellipsoid
Row EllipsoidRow(const Vec& center, const Vec& p) {
  const int n = static_cast<int>(center.size());
  Vec Q(n * n, 0.0), a(n);
  double c = 1.0;
  for (int i = 0; i < n; ++i) {
    Q[i * n + i] = -2.0 * p[i];
    a[i] = 2.0 * p[i] * center[i];
    c -= p[i] * center[i] * center[i];
  }
  return Quadratic(Q, a, c);
}
double RowValue(const Row& r, const Vec& x) {  // without scale or faults: for construction
  const int n = static_cast<int>(x.size());
  double v = r.c + Dot(r.a, x);
  if (!r.Q.empty())
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k) v += 0.5 * r.Q[j * n + k] * x[j] * x[k];
  return v;
}
Vec RowGradient(const Row& r, const Vec& x) {
  const int n = static_cast<int>(x.size());
  Vec g = r.a;
  if (!r.Q.empty())
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k) g[j] += 0.5 * (r.Q[j * n + k] + r.Q[k * n + j]) * x[k];
  return g;
}
// r_k = w_k (x_k - t_k): f = 0.5 |W (x - t)|^2
void ProjectionCost(const Vec& t, const Vec& w, Problem* p) {
  p->residual.clear();
  for (int k = 0; k < p->n; ++k) p->residual.push_back(Affine(Scaled(Unit(p->n, k), w[k]), -w[k] * t[k]));
}
double ProjectionCostValue(const Vec& x, const Vec& t, const Vec& w) {
  double f = 0.0;
  for (std::size_t k = 0; k < x.size(); ++k) f += 0.5 * w[k] * w[k] * (x[k] - t[k]) * (x[k] - t[k]);
  return f;
}

// ---- the convex construction shared by several families ----
struct ConvexSpec {
  int n = 3;
  int num_eq = 0;
  int num_active = 1;      // inequalities through x*
  int num_inactive = 1;    // inequalities strictly satisfied at x* and at the interior point
  double ellipsoid_fraction = 0.0;  // chance that an inequality is an ellipsoid, not affine
  bool balls = false;      // ellipsoids with equal axes (discs)
  bool weighted = false;   // W != I in the cost
  double zero_multiplier_chance = 0.2;  // active rows with mu = 0 (weakly active)
};

// Fills p with a convex problem whose unique minimizer is x* (p->x_opt), with a strictly
// interior point along u (p->feasible) and x* as the corner start when >= 2 rows are active.
void BuildConvex(Rng& rng, const ConvexSpec& spec, Problem* p) {
  const int n = spec.n;
  p->n = n;
  p->convex = true;
  const Vec xs = RandomNormal(rng, n, rng.Uniform(0.5, 2.0));
  std::vector<Vec> eq_rows;
  Vec nu;
  for (int j = 0; j < spec.num_eq; ++j) {
    const Vec a = RandomNormal(rng, n);
    eq_rows.push_back(a);
    p->eq.push_back(Affine(a, -Dot(a, xs)));
    nu.push_back(rng.Normal());
  }
  const std::vector<Vec> onb = Orthonormal(eq_rows);
  Vec u = ProjectOut(onb, RandomNormal(rng, n));
  if (Norm(u) < 1e-6) u = ProjectOut(onb, Unit(n, 0));
  u = Scaled(u, 1.0 / Norm(u));

  // Active rows: their gradient at x* makes an angle < ~70 degrees with u, so u points into
  // the set from x* and the active cone is pointed.
  std::vector<Row> active;
  std::vector<Vec> grads;
  for (int i = 0; i < spec.num_active; ++i) {
    if (rng.Coin(spec.ellipsoid_fraction)) {
      for (int attempt = 0;; ++attempt) {
        Vec pd(n);
        const double common = rng.LogUniform(-0.5, 0.5);
        for (double& v : pd) v = spec.balls ? common : rng.LogUniform(-0.5, 0.5);
        const Vec w = Axpy(u, 0.7, RandomNormal(rng, n));
        Vec Pw(n);
        for (int k = 0; k < n; ++k) Pw[k] = pd[k] * w[k];
        if (Dot(Pw, u) < 0.35 * Norm(Pw) && attempt < 50) continue;
        // Centre x* + rho w and axes scaled so that x* lies on the boundary.
        const double rho = rng.Uniform(0.5, 3.0);
        const Vec center = Axpy(xs, rho, w);
        double q = 0.0;
        for (int k = 0; k < n; ++k) q += pd[k] * rho * w[k] * rho * w[k];
        for (double& v : pd) v /= q;
        active.push_back(EllipsoidRow(center, pd));
        break;
      }
    } else {
      Vec a = RandomNormal(rng, n);
      if (Dot(a, u) < 0.0) a = Scaled(a, -1.0);
      const double need = 0.35 * Norm(a) - Dot(a, u);
      if (need > 0.0) a = Axpy(a, need * 1.2, u);
      active.push_back(Affine(a, -Dot(a, xs)));
    }
    // Exactly on the boundary at x* up to round-off: shift the constant.
    active.back().c -= RowValue(active.back(), xs);
    grads.push_back(RowGradient(active.back(), xs));
  }
  // Interior point x_f = x* + s u, s small enough for every curved active row.
  double s = 0.5;
  for (const Row& r : active)
    for (int k = 0; k < 60 && RowValue(r, Axpy(xs, s, u)) <= 1e-3 * s; ++k) s *= 0.5;
  const Vec xf = Axpy(xs, s, u);
  std::vector<Row> inactive;
  for (int i = 0; i < spec.num_inactive; ++i) {
    if (rng.Coin(spec.ellipsoid_fraction)) {
      Vec pd(n);
      for (double& v : pd) v = rng.LogUniform(-0.5, 0.5);
      const Vec center = Axpy(Scaled(Axpy(xs, 1.0, xf), 0.5), 1.0, RandomNormal(rng, n, 0.3));
      auto q = [&](const Vec& x) {
        double v = 0.0;
        for (int k = 0; k < n; ++k) v += pd[k] * (x[k] - center[k]) * (x[k] - center[k]);
        return v;
      };
      const double scale = 0.5 / std::max({q(xs), q(xf), 1e-6});
      for (double& v : pd) v *= scale * rng.Uniform(0.3, 1.0);
      inactive.push_back(EllipsoidRow(center, pd));
    } else {
      const Vec a = RandomNormal(rng, n);
      const double slack = std::max(0.0, -Dot(a, Scaled(u, s))) + rng.Uniform(0.1, 1.0);
      inactive.push_back(Affine(a, -Dot(a, xs) + slack));
    }
  }
  // Multipliers; at least one positive so that t != x* and f* > 0.
  Vec mu(active.size());
  bool any = false;
  for (double& m : mu) {
    m = rng.Coin(spec.zero_multiplier_chance) ? 0.0 : rng.Uniform(0.1, 1.5);
    any = any || m > 0.0;
  }
  if (!any && !mu.empty()) mu[0] = rng.Uniform(0.1, 1.5);
  Vec w(n, 1.0);
  if (spec.weighted)
    for (double& v : w) v = rng.Uniform(0.5, 2.0);
  Vec sum(n, 0.0);
  for (std::size_t i = 0; i < active.size(); ++i) sum = Axpy(sum, mu[i], grads[i]);
  for (std::size_t j = 0; j < eq_rows.size(); ++j) sum = Axpy(sum, nu[j], eq_rows[j]);
  // W^2 (x* - t) = sum  =>  t = x* - W^-2 sum. sum != 0: its component along u is at least
  // 0.35 mu_i |grad g_i| for the positive mu_i (the equality rows are orthogonal to u).
  Vec t = xs;
  for (int k = 0; k < n; ++k) t[k] -= sum[k] / (w[k] * w[k]);
  ProjectionCost(t, w, p);
  // Interleave active and inactive rows so that the active ones are not always first.
  std::vector<Row> all = active;
  all.insert(all.end(), inactive.begin(), inactive.end());
  for (std::size_t i = all.size(); i > 1; --i) std::swap(all[i - 1], all[rng.Int(0, static_cast<int>(i) - 1)]);
  p->ineq.insert(p->ineq.end(), all.begin(), all.end());
  p->x_opt = xs;
  p->optima = {ProjectionCostValue(xs, t, w)};
  p->feasible = xf;
  if (spec.num_active >= 2) p->corner = xs;
}

// ---- the local minima of a cost along a circle (1-D enumeration) ----
std::vector<double> CircleLocalMinima(const std::function<double(double, double)>& f, double R) {
  const int M = 20000;
  auto at = [&](double th) { return f(R * std::cos(th), R * std::sin(th)); };
  std::vector<double> vals(M);
  for (int i = 0; i < M; ++i) vals[i] = at(2.0 * M_PI * i / M);
  std::vector<double> minima;
  for (int i = 0; i < M; ++i) {
    const double prev = vals[(i + M - 1) % M], next = vals[(i + 1) % M];
    if (!(vals[i] < prev && vals[i] <= next)) continue;
    // Golden-section refinement on the bracket [i - 1, i + 1].
    double a = 2.0 * M_PI * (i - 1) / M, b = 2.0 * M_PI * (i + 1) / M;
    const double g = 0.5 * (std::sqrt(5.0) - 1.0);
    double c = b - g * (b - a), d = a + g * (b - a);
    for (int k = 0; k < 200 && b - a > 1e-15; ++k) {
      if (at(c) < at(d)) {
        b = d;
      } else {
        a = c;
      }
      c = b - g * (b - a);
      d = a + g * (b - a);
    }
    minima.push_back(at(0.5 * (a + b)));
  }
  return minima;
}

// ---- families ----

void GenLinear(Rng& rng, Problem* p) {
  ConvexSpec s;
  s.n = rng.Int(2, kMaxDim);
  s.num_eq = rng.Int(0, s.n - 2);
  s.num_active = rng.Int(1, s.n - s.num_eq);
  s.num_inactive = rng.Int(0, s.n);
  s.weighted = rng.Coin(0.5);
  p->variant = s.num_eq > 0 ? "polytope+affine" : "polytope";
  BuildConvex(rng, s, p);
}

void GenQuadratic(Rng& rng, Problem* p) {
  ConvexSpec s;
  s.n = rng.Int(2, 7);
  s.num_eq = rng.Int(0, s.n - 2);
  s.num_active = rng.Int(1, s.n - s.num_eq);
  s.num_inactive = rng.Int(0, 3);
  s.ellipsoid_fraction = rng.Coin(0.5) ? 1.0 : 0.5;
  s.weighted = rng.Coin(0.5);
  p->variant = s.ellipsoid_fraction == 1.0 ? "ellipsoids" : "ellipsoids+halfspaces";
  BuildConvex(rng, s, p);
}

// Random (nonconvex) quadratic equalities through a known point, with affine inequalities.
void GenQuadraticEq(Rng& rng, Problem* p) {
  const int n = rng.Int(2, 6);
  p->n = n;
  p->variant = "quadratic equalities";
  const Vec xf = RandomNormal(rng, n);
  const int me = rng.Int(1, n - 1);
  for (int j = 0; j < me; ++j) {
    Vec Q(n * n);
    for (int a = 0; a < n; ++a)
      for (int b = a; b < n; ++b) Q[a * n + b] = Q[b * n + a] = rng.Normal();
    Row r = Quadratic(Q, RandomNormal(rng, n), 0.0);
    r.c = -RowValue(r, xf);
    p->eq.push_back(r);
  }
  const int mi = rng.Int(0, 3);
  int through = 0;
  for (int i = 0; i < mi; ++i) {
    const Vec a = RandomNormal(rng, n);
    const bool active = rng.Coin(0.4);
    through += active;
    p->ineq.push_back(Affine(a, -Dot(a, xf) + (active ? 0.0 : rng.Uniform(0.05, 1.0))));
  }
  ProjectionCost(RandomNormal(rng, n, 2.0), Vec(n, 1.0), p);
  p->feasible = xf;
  if (through >= 2) p->corner = xf;
}

// A sphere with half-space cuts (through a known point, with slack, or a small cap).
void GenSphereCuts(Rng& rng, Problem* p) {
  const int n = rng.Int(2, kMaxDim);
  p->n = n;
  const Vec c0 = RandomNormal(rng, n, 0.5);
  const double R = rng.Uniform(0.5, 3.0);
  const Vec xf = Axpy(c0, R, RandomUnit(rng, n));
  p->eq.push_back(SphereRow(c0, R));
  const int k = rng.Int(1, 4);
  int through = 0;
  std::string kinds;
  for (int i = 0; i < k; ++i) {
    const int kind = rng.Int(0, 2);
    if (kind == 0) {  // through x_f, with x_f - c0 on the feasible side
      Vec a = RandomNormal(rng, n);
      if (Dot(a, Axpy(c0, -1.0, xf)) > 0.0) a = Scaled(a, -1.0);
      p->ineq.push_back(Affine(a, -Dot(a, xf)));
      ++through;
      kinds += "T";
    } else if (kind == 1) {
      const Vec a = RandomNormal(rng, n);
      p->ineq.push_back(Affine(a, -Dot(a, xf) + rng.Uniform(0.05, 2.0)));
      kinds += "S";
    } else {  // a cap of angular radius alpha around x_f
      const double alpha = rng.LogUniform(-3.0, -0.3);
      const Vec a = Scaled(Axpy(xf, -1.0, c0), 1.0 / R);
      p->ineq.push_back(Affine(a, -Dot(a, c0) - R * std::cos(alpha)));
      kinds += "C";
    }
  }
  p->variant = "sphere, cuts " + kinds;
  ProjectionCost(Axpy(c0, 1.0, RandomNormal(rng, n, 2.0 * R)), Vec(n, 1.0), p);
  p->feasible = xf;
  if (through >= 2) p->corner = xf;
  p->center = c0;
}

// A convex base plus duplicated, scaled and implied rows: the set, and so the optimum, do not
// change.
void GenRedundant(Rng& rng, Problem* p) {
  ConvexSpec s;
  s.n = rng.Int(2, 5);
  s.num_eq = rng.Int(0, s.n - 2);
  s.num_active = rng.Int(1, s.n - s.num_eq);
  s.num_inactive = rng.Int(0, 2);
  s.ellipsoid_fraction = rng.Coin(0.5) ? 0.5 : 0.0;
  BuildConvex(rng, s, p);
  std::string what;
  const int extra = rng.Int(1, 3);
  for (int e = 0; e < extra; ++e) {
    const int kind = rng.Int(0, 5);
    if (kind == 0 && !p->eq.empty()) {  // exact duplicate equality
      p->eq.push_back(p->eq[rng.Int(0, static_cast<int>(p->eq.size()) - 1)]);
      what += " dup-eq";
    } else if (kind == 1 && !p->eq.empty()) {  // scaled copy of an equality
      Row r = p->eq[rng.Int(0, static_cast<int>(p->eq.size()) - 1)];
      r.scale *= rng.Coin(0.5) ? -3.0 : 1e-3;
      p->eq.push_back(r);
      what += " scaled-eq";
    } else if (kind == 2 && p->eq.size() >= 2) {  // a combination of two equalities
      Row r = p->eq[0];
      const double l = rng.Uniform(0.5, 2.0);
      for (int i = 0; i < p->n; ++i) r.a[i] += l * p->eq[1].a[i];
      r.c += l * p->eq[1].c;
      p->eq.push_back(r);
      what += " sum-eq";
    } else if (kind == 3 && !p->eq.empty()) {  // an equality also as two inequalities
      const Row& h = p->eq[rng.Int(0, static_cast<int>(p->eq.size()) - 1)];
      p->ineq.push_back(h);
      p->ineq.push_back(Negated(h));
      what += " eq-as-ineqs";
    } else if (kind == 4) {  // duplicate inequality, maybe scaled
      Row r = p->ineq[rng.Int(0, static_cast<int>(p->ineq.size()) - 1)];
      if (rng.Coin(0.5)) r.scale *= rng.Uniform(0.1, 10.0);
      p->ineq.push_back(r);
      what += " dup-ineq";
    } else {  // an implied inequality: the sum of two (or one and a positive constant)
      const Row& a = p->ineq[rng.Int(0, static_cast<int>(p->ineq.size()) - 1)];
      const Row& b = p->ineq[rng.Int(0, static_cast<int>(p->ineq.size()) - 1)];
      Row r = a;
      if (r.Q.empty() && !b.Q.empty()) r.Q.assign(p->n * p->n, 0.0);
      for (std::size_t i = 0; i < b.Q.size(); ++i) r.Q[i] += b.Q[i];
      for (int i = 0; i < p->n; ++i) r.a[i] += b.a[i];
      r.c += b.c;
      p->ineq.push_back(r);
      what += " implied-ineq";
    }
  }
  p->variant = "redundant:" + what;
}

// Inequalities that touch the equality set tangentially (or a ball tangentially).
void GenTangent(Rng& rng, Problem* p) {
  const int v = rng.Int(0, 4);
  auto box = [&](int n, double R) {
    for (int i = 0; i < n; ++i) {
      p->ineq.push_back(Affine(Scaled(Unit(n, i), -1.0), R));  // R - x_i >= 0
      p->ineq.push_back(Affine(Unit(n, i), R));                // R + x_i >= 0
    }
  };
  auto target_off_circle = [&](int n, double R) {
    const double r = rng.Coin(0.5) ? rng.Uniform(0.2, 0.8) : rng.Uniform(1.3, 3.0);
    return Scaled(RandomUnit(rng, n), r * R);
  };
  if (v == 0 || v == 2) {  // circle (2-D) or sphere (3-D) in the box |x_i| <= R
    const int n = v == 0 ? 2 : 3;
    const double R = rng.Coin(0.5) ? 1.0 : rng.LogUniform(-1.0, 1.0);
    p->n = n;
    p->variant = n == 2 ? "circle in box |x_i| <= R" : "sphere in box |x_i| <= R";
    p->eq.push_back(SphereRow(Vec(n, 0.0), R));
    box(n, R);
    const Vec t = target_off_circle(n, R);
    ProjectionCost(t, Vec(n, 1.0), p);
    // The only local minimum on the sphere is R t / |t|, and the box cuts nothing off.
    p->optima = {0.5 * (Norm(t) - R) * (Norm(t) - R)};
    p->feasible = Scaled(RandomUnit(rng, n), R);
    p->corner = Scaled(Unit(n, rng.Int(0, n - 1)), rng.Coin(0.5) ? R : -R);  // a touching point
    p->center = Vec(n, 0.0);
  } else if (v == 1) {  // Rosenbrock on the unit circle with y in [-1, 1]
    p->n = 2;
    p->variant = "rosenbrock on circle, |y| <= 1";
    p->eq.push_back(SphereRow(Vec(2, 0.0), 1.0));
    p->ineq.push_back(Affine({0.0, -1.0}, 1.0));
    p->ineq.push_back(Affine({0.0, 1.0}, 1.0));
    Vec Q = {-20.0, 0.0, 0.0, 0.0};  // r1 = 10 (y - x^2)
    p->residual.push_back(Quadratic(Q, {0.0, 10.0}, 0.0));
    p->residual.push_back(Affine({-1.0, 0.0}, 1.0));  // r2 = 1 - x
    p->optima = CircleLocalMinima(
        [](double x, double y) {
          return 0.5 * (100.0 * (y - x * x) * (y - x * x) + (1.0 - x) * (1.0 - x));
        },
        1.0);
    const double th = rng.Uniform(0.0, 2.0 * M_PI);
    p->feasible = {std::cos(th), std::sin(th)};
    p->corner = {0.0, rng.Coin(0.5) ? 1.0 : -1.0};
    p->center = {0.0, 0.0};
  } else if (v == 3) {  // the ball |x| <= R in the box |x_i| <= R: convex, tangent at the axes
    const int n = rng.Int(2, 3);
    const double R = rng.Coin(0.5) ? 1.0 : rng.LogUniform(-1.0, 1.0);
    p->n = n;
    p->variant = "ball in box |x_i| <= R";
    p->ineq.push_back(Negated(SphereRow(Vec(n, 0.0), R)));
    box(n, R);
    Vec dir = rng.Coin(0.4) ? Scaled(Unit(n, rng.Int(0, n - 1)), rng.Coin(0.5) ? 1.0 : -1.0)
                            : RandomUnit(rng, n);
    const Vec t = Scaled(dir, R * rng.Uniform(1.3, 3.0));
    ProjectionCost(t, Vec(n, 1.0), p);
    p->convex = true;
    p->x_opt = Scaled(dir, R);
    p->optima = {0.5 * (Norm(t) - R) * (Norm(t) - R)};
    p->feasible = Scaled(RandomUnit(rng, n), R * rng.Uniform(0.0, 0.9));
    p->corner = Scaled(Unit(n, rng.Int(0, n - 1)), rng.Coin(0.5) ? R : -R);
    p->center = Vec(n, 0.0);
  } else {  // the unit circle with y >= -1 (touching at (0, -1)), pulled towards (0, -s)
    p->n = 2;
    p->variant = "circle with y >= -1";
    p->eq.push_back(SphereRow(Vec(2, 0.0), 1.0));
    p->ineq.push_back(Affine({0.0, 1.0}, 1.0));
    const double s = rng.Uniform(1.5, 3.0);
    const double t0 = rng.Coin(0.5) ? 0.0 : rng.Uniform(-0.3, 0.3);
    const Vec t = {t0, -s};
    ProjectionCost(t, Vec(2, 1.0), p);
    p->optima = {0.5 * (Norm(t) - 1.0) * (Norm(t) - 1.0)};
    const double th = rng.Uniform(0.0, 2.0 * M_PI);
    p->feasible = {std::cos(th), std::sin(th)};
    p->corner = {0.0, -1.0};
    p->center = {0.0, 0.0};
  }
}

// More inequalities active at x* than the tangent space has dimensions.
void GenCorner(Rng& rng, Problem* p) {
  ConvexSpec s;
  s.n = rng.Int(2, 4);
  s.num_eq = rng.Coin(0.3) ? 1 : 0;
  s.num_active = s.n - s.num_eq + rng.Int(1, 3);
  s.num_inactive = rng.Int(0, 2);
  const int kind = rng.Int(0, 2);
  s.ellipsoid_fraction = kind == 0 ? 0.0 : (kind == 1 ? 1.0 : 0.5);
  s.balls = kind == 1;
  s.zero_multiplier_chance = 0.3;
  BuildConvex(rng, s, p);
  p->variant = std::string(kind == 0 ? "halfspaces" : (kind == 1 ? "discs" : "mixed")) + ", " +
               std::to_string(s.num_active) + " active in tangent dim " +
               std::to_string(s.n - s.num_eq);
}

// Sets that are empty by a margin far above the tolerances.
void GenEmpty(Rng& rng, Problem* p) {
  const int v = rng.Int(0, 6);
  const int n = rng.Int(2, 4);
  p->n = n;
  p->empty = true;
  const Vec c0 = RandomNormal(rng, n, 0.5);
  const double R = rng.Uniform(0.5, 2.0);
  switch (v) {
    case 0: {  // s (x0^2 + x1^2 + 1) = 0
      Vec Q(n * n, 0.0);
      Q[0] = 2.0;
      if (rng.Coin(0.5)) Q[n + 1] = 2.0;
      Row r = Quadratic(Q, Vec(n, 0.0), 1.0);
      r.scale = rng.Coin(0.5) ? 1.0 : rng.LogUniform(-3.0, 3.0);
      p->eq.push_back(r);
      p->variant = "x^2 + 1 = 0";
      p->center = Vec(n, 0.0);
      break;
    }
    case 1: {  // a.x = b and lambda (a.x - b - delta) = 0
      const Vec a = RandomNormal(rng, n);
      const double b = rng.Normal();
      p->eq.push_back(Affine(a, -b));
      Row r = Affine(a, -b - rng.LogUniform(-3.0, 0.0) * Norm(a));
      r.scale = rng.Uniform(0.5, 2.0) * (rng.Coin(0.5) ? 1.0 : -1.0);
      p->eq.push_back(r);
      p->variant = "parallel affine equalities";
      break;
    }
    case 2: {  // a_1..a_k, a_k+1 = -sum l_i a_i with inconsistent offsets
      const int k = rng.Int(1, n);
      Vec sum(n, 0.0);
      double bsum = 0.0;
      for (int i = 0; i < k; ++i) {
        const Vec a = RandomNormal(rng, n);
        const double b = rng.Normal(), l = rng.Uniform(0.2, 2.0);
        p->ineq.push_back(Affine(a, -b));  // a.x - b >= 0
        sum = Axpy(sum, l, a);
        bsum += l * b;
      }
      const double delta = rng.LogUniform(-3.0, 0.0);
      p->ineq.push_back(Affine(Scaled(sum, -1.0), -(delta - bsum)));  // -sum.x - b' >= 0
      p->variant = "inconsistent affine inequalities";
      break;
    }
    case 3: {  // sphere and a cut that misses it
      const Vec a = RandomUnit(rng, n);
      p->eq.push_back(SphereRow(c0, R));
      p->ineq.push_back(Affine(a, -(Dot(a, c0) + R + rng.LogUniform(-4.0, 0.0))));
      p->variant = "cut misses the sphere";
      p->center = c0;
      break;
    }
    case 4: {  // ball and a half-space that misses it (inequalities only)
      const Vec a = RandomUnit(rng, n);
      p->ineq.push_back(Negated(SphereRow(c0, R)));
      p->ineq.push_back(Affine(a, -(Dot(a, c0) + R + rng.LogUniform(-4.0, 0.0))));
      p->variant = "half-space misses the ball";
      p->center = c0;
      break;
    }
    case 5: {  // two disjoint spheres
      p->eq.push_back(SphereRow(c0, R));
      p->eq.push_back(SphereRow(Axpy(c0, 2.0 * R + rng.LogUniform(-3.0, 0.5), RandomUnit(rng, n)), R));
      p->variant = "two disjoint spheres";
      p->center = c0;
      break;
    }
    default: {  // a sphere inside the excluded region of a smaller ball constraint
      p->eq.push_back(SphereRow(c0, R));
      p->ineq.push_back(Negated(SphereRow(c0, R * rng.Uniform(0.3, 0.99))));
      p->variant = "sphere outside a ball constraint";
      p->center = c0;
      break;
    }
  }
  ProjectionCost(RandomNormal(rng, n, 2.0), Vec(n, 1.0), p);
}

// A convex or sphere problem with a functor that fails (false, NaN, Inf) or returns 1e150 in a
// region x_k > threshold; the region may contain the known feasible point.
void GenFaulty(Rng& rng, Problem* p) {
  if (rng.Coin(0.5)) {
    GenSphereCuts(rng, p);
  } else {
    ConvexSpec s;
    s.n = rng.Int(2, 5);
    s.num_eq = rng.Int(0, 1);
    s.num_active = rng.Int(1, s.n - s.num_eq);
    s.num_inactive = rng.Int(0, 2);
    s.ellipsoid_fraction = 0.5;
    BuildConvex(rng, s, p);
    p->variant = "convex base";
  }
  // The region can cut the optimum off: no optimum check.
  p->optima.clear();
  p->convex = false;
  p->faulty = true;
  static const char* const kMode[] = {"", "false", "NaN", "Inf", "1e150"};
  std::string what;
  const int faults = rng.Int(1, 2);
  for (int f = 0; f < faults; ++f) {
    const int where = rng.Int(0, 2);
    std::vector<Row>* rows = where == 0 ? &p->eq : (where == 1 ? &p->ineq : &p->residual);
    if (rows->empty()) rows = &p->residual;
    Row& r = (*rows)[rng.Int(0, static_cast<int>(rows->size()) - 1)];
    r.fault = static_cast<Fault>(rng.Int(1, 4));
    r.fault_coord = rng.Int(0, p->n - 1);
    const double ref = p->feasible.empty() ? 0.0 : p->feasible[r.fault_coord];
    r.fault_threshold = rng.Coin(0.1) ? -kInf : ref + rng.Uniform(-1.0, 1.5);
    r.huge_sign = rng.Coin(0.5) ? 1.0 : -1.0;
    what += std::string(" ") + (rows == &p->eq ? "h" : (rows == &p->ineq ? "g" : "r")) + ":" +
            kMode[static_cast<int>(r.fault)];
  }
  p->variant += ";" + what;
}

// A convex base with constraint rows multiplied by 1e-6 .. 1e6.
void GenScaledConstraints(Rng& rng, Problem* p) {
  ConvexSpec s;
  s.n = rng.Int(2, 5);
  s.num_eq = rng.Int(0, s.n - 2);
  s.num_active = rng.Int(1, s.n - s.num_eq);
  s.num_inactive = rng.Int(0, 2);
  s.ellipsoid_fraction = rng.Coin(0.5) ? 0.5 : 0.0;
  BuildConvex(rng, s, p);
  const double e = rng.Uniform(-6.0, 6.0);
  double smallest = std::numeric_limits<double>::infinity();
  for (Row& r : p->eq) smallest = std::min(smallest, r.scale = std::pow(10.0, e + rng.Uniform(-0.5, 0.5)));
  for (Row& r : p->ineq) smallest = std::min(smallest, r.scale = std::pow(10.0, e + rng.Uniform(-0.5, 0.5)));
  if (std::isfinite(smallest)) p->constraint_unit = smallest;
  char buf[64];
  std::snprintf(buf, sizeof buf, "constraints x 1e%+.1f", e);
  p->variant = buf;
}

// A convex base with residuals multiplied by 1e-6 .. 1e6 (the cost by the square).
void GenScaledCost(Rng& rng, Problem* p) {
  ConvexSpec s;
  s.n = rng.Int(2, 5);
  s.num_eq = rng.Int(0, s.n - 2);
  s.num_active = rng.Int(1, s.n - s.num_eq);
  s.num_inactive = rng.Int(0, 2);
  s.ellipsoid_fraction = rng.Coin(0.5) ? 0.5 : 0.0;
  s.weighted = true;
  BuildConvex(rng, s, p);
  const double e = rng.Uniform(-6.0, 6.0);
  const double scale = std::pow(10.0, e);
  for (Row& r : p->residual) r.scale = scale;
  for (double& f : p->optima) f *= scale * scale;
  p->cost_unit = scale * scale;
  char buf[64];
  std::snprintf(buf, sizeof buf, "residuals x 1e%+.1f", e);
  p->variant = buf;
}

}  // namespace

const std::vector<FamilyInfo>& Families() {
  static const std::vector<FamilyInfo> kFamilies = {
      {"linear", "affine equalities and inequalities (a polytope), projection cost; convex, known optimum", GenLinear},
      {"quadratic", "ellipsoid and affine inequalities, affine equalities, weighted projection; convex, known optimum", GenQuadratic},
      {"quadratic_eq", "random nonconvex quadratic equalities through a known point, affine inequalities", GenQuadraticEq},
      {"sphere_cuts", "a sphere with half-space cuts (through a point, with slack, small caps)", GenSphereCuts},
      {"redundant", "a convex base with duplicated, scaled and implied rows; known optimum", GenRedundant},
      {"tangent", "inequalities tangent to the equality set: circle/sphere in a box, Rosenbrock on the circle with |y| <= 1, ball in a box, circle with y >= -1; known local minima", GenTangent},
      {"corner", "more active inequalities at the optimum than tangent dimensions; convex, known optimum", GenCorner},
      {"empty", "empty sets: x^2 + 1 = 0, inconsistent affine rows, a cut missing the sphere or the ball, disjoint spheres", GenEmpty},
      {"faulty", "functors that return false, NaN, Inf or 1e150 in a region", GenFaulty},
      {"scaled_constraints", "a convex base with every constraint multiplied by 1e-6 .. 1e6; known optimum", GenScaledConstraints},
      {"scaled_cost", "a convex base with the residuals multiplied by 1e-6 .. 1e6; known optimum", GenScaledCost},
  };
  return kFamilies;
}

int FindFamily(const std::string& name) {
  const auto& f = Families();
  for (std::size_t i = 0; i < f.size(); ++i)
    if (name == f[i].name) return static_cast<int>(i);
  return -1;
}

namespace {
std::uint64_t HashName(const char* s) {  // FNV-1a: a family's cases do not depend on the list
  std::uint64_t h = 1469598103934665603ULL;
  for (; *s; ++s) h = (h ^ static_cast<unsigned char>(*s)) * 1099511628211ULL;
  return h;
}
}  // namespace

Case MakeCase(int family, std::uint64_t seed) {
  const FamilyInfo& info = Families()[family];
  Rng rng(Mix(seed, HashName(info.name)));
  Case c;
  c.problem.family = info.name;
  info.generate(rng, &c.problem);
  const Problem& p = c.problem;
  // The start: weights over the kinds this problem offers.
  struct Choice {
    StartKind kind;
    double weight;
  };
  std::vector<Choice> kinds = {{StartKind::kInfeasible, 3.0}, {StartKind::kFar, 2.0}, {StartKind::kNaN, 0.7}};
  if (!p.feasible.empty()) kinds.push_back({StartKind::kFeasible, 3.0});
  if (!p.corner.empty()) kinds.push_back({StartKind::kCorner, 2.0});
  if (!p.center.empty()) kinds.push_back({StartKind::kSymmetric, 1.0});
  double total = 0.0;
  for (const Choice& k : kinds) total += k.weight;
  double pick = rng.Uniform(0.0, total);
  c.start_kind = kinds.back().kind;
  for (const Choice& k : kinds) {
    if (pick < k.weight) {
      c.start_kind = k.kind;
      break;
    }
    pick -= k.weight;
  }
  const Vec base = p.feasible.empty() ? Vec(p.n, 0.0) : p.feasible;
  switch (c.start_kind) {
    case StartKind::kFeasible: c.x0 = p.feasible; break;
    case StartKind::kInfeasible:
      c.x0 = Axpy(base, 1.0, RandomNormal(rng, p.n, rng.LogUniform(-3.0, 0.5)));
      break;
    case StartKind::kFar:
      c.x0 = Axpy(base, rng.LogUniform(3.0, 12.0), RandomUnit(rng, p.n));
      break;
    case StartKind::kCorner: c.x0 = p.corner; break;
    case StartKind::kSymmetric: c.x0 = p.center; break;
    case StartKind::kNaN:
      c.x0 = base;
      if (rng.Coin(0.5)) {
        c.x0[rng.Int(0, p.n - 1)] = kNaN;
      } else {
        for (double& v : c.x0) v = kNaN;
      }
      break;
  }
  if ((p.eq.empty() || p.ineq.empty()) && rng.Coin(0.25)) c.layout = Layout::kPadded;
  return c;
}

}  // namespace fuzz
