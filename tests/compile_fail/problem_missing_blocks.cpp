// Must not compile: a factor with neither Blocks nor kInputSize.
#include <cmc/problem.hpp>
struct NoSizes {
  static constexpr int kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<3, T>& b,
                  cmc::Vector<1, T>& h) const {
    h[0] = a.dot(b);
    return true;
  }
};
int main() {
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>(), q = problem.AddVariable<3>();
  return problem.AddEquality(NoSizes{}, p, q).id;
}
