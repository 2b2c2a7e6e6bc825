// Must not compile: the call operator only accepts double, so it cannot be differentiated.
#include <cmc/cmc.hpp>
struct DoubleOnly {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  bool operator()(const cmc::Vector<3>& x, cmc::Vector<1>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};
int main() {
  cmc::Cmc m{cmc::Equalities{DoubleOnly{}}};
  return m.ambient_size();
}
