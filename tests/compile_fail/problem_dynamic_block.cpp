// Must not compile: a Dynamic block without `int block_size(int k) const`.
#include <cmc/problem.hpp>
struct Tail {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<3, cmc::Dynamic>;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<cmc::Dynamic, T>& w,
                  cmc::Vector<1, T>& h) const {
    h[0] = a.sum() + w.sum();
    return true;
  }
};
int main() {
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>();
  const auto w = problem.AddVariable<cmc::Dynamic>(Eigen::VectorXd::Zero(4));
  return problem.AddEquality(Tail{}, p, w).id;
}
