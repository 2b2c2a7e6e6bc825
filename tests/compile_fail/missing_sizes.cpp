// Must not compile: the functor has no kInputSize / kOutputSize.
#include <cmc/cmc.hpp>
struct NoSizes {
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};
int main() {
  cmc::Vector<1> y;
  return static_cast<int>(cmc::Evaluate(NoSizes{}, cmc::Vector<3>::Zero(), &y));
}
