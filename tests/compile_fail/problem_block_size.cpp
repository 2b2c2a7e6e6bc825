// Must not compile: a 2-vector variable passed where the factor's Blocks say 3.
#include <cmc/problem.hpp>
struct Distance {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<3, 3>;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<3, T>& b,
                  cmc::Vector<1, T>& h) const {
    h[0] = (a - b).squaredNorm() - 1.0;
    return true;
  }
};
int main() {
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>();
  const auto q = problem.AddVariable<2>();
  return problem.AddEquality(Distance{}, p, q).id;
}
