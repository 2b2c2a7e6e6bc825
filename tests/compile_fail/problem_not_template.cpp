// Must not compile: a call operator written for double only (AD needs a template on T).
#include <cmc/problem.hpp>
struct DoubleOnly {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<3, 2>;
  bool operator()(const cmc::Vector<3>& a, const cmc::Vector<2>& b, cmc::Vector<1>& h) const {
    h[0] = a.sum() * b.sum();
    return true;
  }
};
int main() {
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>();
  const auto q = problem.AddVariable<2>();
  return problem.AddInequality(DoubleOnly{}, p, q).id;
}
