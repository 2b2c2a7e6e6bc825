// Must not compile: the call operator's blocks are in another order than Blocks.
#include <cmc/problem.hpp>
struct Swapped {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<3, 2>;
  template <class T>
  bool operator()(const cmc::Vector<2, T>& a, const cmc::Vector<3, T>& b,
                  cmc::Vector<1, T>& h) const {
    h[0] = a.sum() + b.sum();
    return true;
  }
};
int main() {
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>();
  const auto q = problem.AddVariable<2>();
  return problem.AddEquality(Swapped{}, p, q).id;
}
