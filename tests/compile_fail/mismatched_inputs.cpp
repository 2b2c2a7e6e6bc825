// Must not compile: two functors of one Cmc with different input sizes.
#include <cmc/cmc.hpp>
template <int N>
struct Norm {
  static constexpr int kInputSize = N, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<N, T>& x, cmc::Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};
int main() {
  cmc::Cmc m{cmc::Equalities{Norm<3>{}}, cmc::Inequalities{Norm<4>{}}};
  return m.ambient_size();
}
