// Must not compile: a factor that reads no variable.
#include <cmc/problem.hpp>
struct Nothing {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<>;
  template <class T>
  bool operator()(cmc::Vector<1, T>& h) const {
    h[0] = T(1.0);
    return true;
  }
};
int main() {
  cmc::Problem problem;
  return problem.AddEquality(Nothing{}).id;
}
