// Must not compile: a vector passed where a cmc::Variable handle belongs.
#include <cmc/problem.hpp>
struct UnitSphere {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};
int main() {
  cmc::Problem problem;
  const cmc::Vector<3> x(1, 0, 0);
  return problem.AddEquality(UnitSphere{}, x).id;
}
