// Must not compile: AddCost without its sigma.
#include <cmc/problem.hpp>
struct Spring {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<3, 3>;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<3, T>& b,
                  cmc::Vector<3, T>& r) const {
    r = a - b;
    return true;
  }
};
int main() {
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>(), q = problem.AddVariable<3>(), s = problem.AddVariable<3>();
  return problem.AddCost(Spring{}, p, q, s).id;
}
