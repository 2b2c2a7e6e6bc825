// cmc/internal/disjoint_sets.hpp: union-find over variable ids, used by cmc::Problem to find
// the constraint-connected components.
//
//   cmc::internal::DisjointSets sets(5);
//   sets.Union(0, 3);
//   bool same = sets.Find(3) == sets.Find(0);   // true
//
// Union by size with path halving: near-constant time per operation, so finding the components
// of a 30,000-variable trajectory costs a few linear passes. Which element ends up as a root is
// an implementation detail; cmc::Problem labels components by their first variable id, so the
// result does not depend on it.
#pragma once

#include <numeric>
#include <utility>
#include <vector>

namespace cmc {
namespace internal {

class DisjointSets {
 public:
  explicit DisjointSets(int n) : parent_(static_cast<std::size_t>(n)), size_(parent_.size(), 1) {
    std::iota(parent_.begin(), parent_.end(), 0);
  }

  int Find(int i) {
    while (parent_[At(i)] != i) {
      parent_[At(i)] = parent_[At(parent_[At(i)])];  // path halving
      i = parent_[At(i)];
    }
    return i;
  }

  void Union(int a, int b) {
    a = Find(a);
    b = Find(b);
    if (a == b) return;
    if (size_[At(a)] < size_[At(b)]) std::swap(a, b);
    parent_[At(b)] = a;
    size_[At(a)] += size_[At(b)];
  }

 private:
  static std::size_t At(int i) { return static_cast<std::size_t>(i); }
  std::vector<int> parent_;
  std::vector<int> size_;
};

}  // namespace internal
}  // namespace cmc
