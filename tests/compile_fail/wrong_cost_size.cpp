// Must not compile: the cost takes 2 variables, the manifold has 3.
#include <cmc/cmc.hpp>
template <int N>
struct Norm {
  static constexpr int kInputSize = N, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<N, T>& x, cmc::Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};
int main() {
  cmc::Cmc m{cmc::Equalities{Norm<3>{}}};
  cmc::Vector<3> x(1, 0, 0);
  return cmc::GradientDescent<>{}.Solve(m, Norm<2>{}, &x).iterations;
}
