// Must not compile: as many equality outputs as variables (a fixed tangent size of 0).
#include <cmc/cmc.hpp>
struct TwoLines {
  static constexpr int kInputSize = 2, kOutputSize = 2;
  template <class T>
  bool operator()(const cmc::Vector<2, T>& x, cmc::Vector<2, T>& h) const {
    h[0] = x[0] + x[1] - 1.0;
    h[1] = x[0] - x[1];
    return true;
  }
};
int main() {
  cmc::Cmc m{cmc::Equalities{TwoLines{}}};
  return m.ambient_size();
}
