// Must not compile: the output vector has the wrong size in the signature.
#include <cmc/cmc.hpp>
struct WrongOut {
  static constexpr int kInputSize = 3, kOutputSize = 2;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};
int main() {
  cmc::Cmc m{cmc::Equalities{WrongOut{}}};
  return m.ambient_size();
}
