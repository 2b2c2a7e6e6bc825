// cmc/small_vector.hpp: a vector that keeps its first kInline elements inside the object, so that
// the short lists a solve reports (the active set of a Summary) cost no heap allocation. A longer
// list moves to a std::vector on the element that does not fit.
//
//   cmc::SmallVector<int, 4> v;   // no allocation until a fifth element
//   v.push_back(3);
//   for (int i : v) use(i);
#pragma once

#include <array>
#include <cstddef>
#include <initializer_list>
#include <vector>

namespace cmc {

template <class T, std::size_t kInline>
class SmallVector {
 public:
  using value_type = T;
  using size_type = std::size_t;
  using iterator = T*;
  using const_iterator = const T*;

  SmallVector() = default;
  SmallVector(std::initializer_list<T> init) {
    for (const T& v : init) push_back(v);
  }

  std::size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  /// True while the elements live inside the object (a cleared list may still hold heap
  /// capacity from before).
  bool is_inline() const { return size_ <= kInline; }

  T* data() { return is_inline() ? inline_.data() : heap_.data(); }
  const T* data() const { return is_inline() ? inline_.data() : heap_.data(); }
  T& operator[](std::size_t i) { return data()[i]; }
  const T& operator[](std::size_t i) const { return data()[i]; }
  T* begin() { return data(); }
  T* end() { return data() + size_; }
  const T* begin() const { return data(); }
  const T* end() const { return data() + size_; }

  void push_back(const T& v) {
    if (size_ < kInline) {
      inline_[size_] = v;
    } else {
      // From here on every element is on the heap, so data() stays one contiguous block.
      if (size_ == kInline) heap_.assign(inline_.begin(), inline_.end());
      heap_.push_back(v);
    }
    ++size_;
  }

  /// Empties the list; heap capacity is kept, so refilling a reused object does not allocate.
  void clear() {
    size_ = 0;
    heap_.clear();
  }

  friend bool operator==(const SmallVector& a, const SmallVector& b) {
    if (a.size_ != b.size_) return false;
    for (std::size_t i = 0; i < a.size_; ++i)
      if (!(a[i] == b[i])) return false;
    return true;
  }
  friend bool operator!=(const SmallVector& a, const SmallVector& b) { return !(a == b); }

 private:
  std::array<T, kInline> inline_{};
  std::vector<T> heap_;
  std::size_t size_ = 0;
};

}  // namespace cmc
