// Must not compile: a 4-vector as the initial value of a 3-variable.
#include <cmc/problem.hpp>
int main() {
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>(cmc::Vector<4>::Zero());
  return p.id();
}
