// Hock-Schittkowski problem layer of the hs_suite benchmark: reads the "hs-problems/1" JSON file,
// parses each objective/constraint string once into a flat postfix program and evaluates it
// for double, for Eigen::AutoDiffScalar (first derivatives) and in a dedicated second-order forward
// mode (value, gradient and Hessian) that IPOPT's exact Hessian and cmc's Newton driver use.
//
// Header-only; depends on Eigen (with unsupported/AutoDiff) and nlohmann/json only.
#pragma once

#include <Eigen/Dense>
#include <unsupported/Eigen/AutoDiff>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace hs {

// An arithmetic expression in x1..xn, stored as a postfix (stack machine) program.
class Expression {
 public:
  enum class Op : std::uint8_t {
    kConst,     // push value
    kVar,       // push x[index]
    kNeg,
    kAdd,
    kSub,
    kMul,
    kDiv,
    kPowInt,    // top := top^index, index a small integer: repeated multiplication
    kPowConst,  // top := top^value, a constant non-small-integer exponent
    kPow,       // b e -> b^e with a variable exponent
    kExp,
    kLog,
    kSin,
    kCos,
    kSqrt,
  };
  struct Instruction {
    Op op;
    int index;     // variable index (0-based) for kVar, exponent for kPowInt
    double value;  // constant for kConst, exponent for kPowConst
  };

  // Integer exponents up to this magnitude are unrolled into multiplications: exact sign for
  // negative bases and no pow() call; larger or fractional ones go through std::pow.
  static constexpr int kMaxUnrolledPower = 4;

  Expression() = default;

  // Parses `text` (grammar in hs_problems.json). Throws std::runtime_error naming the position
  // and the text on a syntax error or on a variable outside x1..x<num_variables>.
  static Expression Parse(const std::string& text, int num_variables) {
    Parser parser(text, num_variables);
    Expression e;
    e.text_ = text;
    e.num_variables_ = num_variables;
    e.program_ = parser.Run();
    e.ComputeMaxDepth();
    return e;
  }

  const std::string& text() const { return text_; }
  int num_variables() const { return num_variables_; }
  const std::vector<Instruction>& program() const { return program_; }
  // True when the whole expression folded to a single constant (no variable dependence).
  bool is_constant() const { return program_.size() == 1 && program_[0].op == Op::kConst; }

  // Value at x[0..n-1]. T is double or an Eigen::AutoDiffScalar (x[k] carrying its derivatives).
  template <class T>
  T Evaluate(const T* x) const {
    if constexpr (std::is_same_v<T, double>) {
      // Reused per thread so the hot double path never allocates after warm-up.
      thread_local std::vector<double> stack;
      return Run(x, stack);
    } else {
      std::vector<T> stack;
      return Run(x, stack);
    }
  }

  // Exact value, gradient and Hessian by second-order forward mode: every stack entry carries
  // (value, gradient, Hessian). gradient/hessian may be null; a null hessian skips all O(n^2)
  // work (first-order mode). Outputs are resized to n / n x n.
  void EvaluateSecondOrder(const double* x, double* value, Eigen::VectorXd* gradient,
                           Eigen::MatrixXd* hessian) const {
    if (program_.empty()) throw std::logic_error("hs::Expression: evaluating an unparsed expression");
    const int n = num_variables_;
    const bool want_h = hessian != nullptr;
    thread_local std::vector<Dual2> stack;
    if (stack.size() < static_cast<std::size_t>(max_depth_)) stack.resize(max_depth_);
    for (int i = 0; i < max_depth_; ++i) stack[i].Resize(n, want_h);

    int top = -1;  // index of the top entry
    for (const Instruction& in : program_) {
      switch (in.op) {
        case Op::kConst: {
          Dual2& r = stack[++top];
          r.v = in.value;
          r.g.setZero();
          if (want_h) r.h.setZero();
          break;
        }
        case Op::kVar: {
          Dual2& r = stack[++top];
          r.v = x[in.index];
          r.g.setZero();
          r.g[in.index] = 1.0;
          if (want_h) r.h.setZero();
          break;
        }
        case Op::kNeg: {
          Dual2& a = stack[top];
          a.v = -a.v;
          a.g = -a.g;
          if (want_h) a.h = -a.h;
          break;
        }
        case Op::kAdd:
        case Op::kSub: {
          Dual2& a = stack[top - 1];
          const Dual2& b = stack[top];
          const double s = in.op == Op::kAdd ? 1.0 : -1.0;
          a.v += s * b.v;
          a.g += s * b.g;
          if (want_h) a.h += s * b.h;
          --top;
          break;
        }
        case Op::kMul: {
          Dual2& a = stack[top - 1];
          const Dual2& b = stack[top];
          // (ab)'' = a''b + ab'' + a'b'^T + b'a'^T; the Hessian must use the old gradients.
          if (want_h) {
            a.h *= b.v;
            a.h += a.v * b.h;
            a.h.noalias() += a.g * b.g.transpose();
            a.h.noalias() += b.g * a.g.transpose();
          }
          a.g = b.v * a.g + a.v * b.g;
          a.v *= b.v;
          --top;
          break;
        }
        case Op::kDiv: {
          Dual2& a = stack[top - 1];
          const Dual2& b = stack[top];
          // q = a/b from q*b = a: q' = (a' - q b')/b, q'' = (a'' - q b'' - q'b'^T - b'q'^T)/b.
          const double q = a.v / b.v;
          a.g = (a.g - q * b.g) / b.v;
          if (want_h) {
            a.h -= q * b.h;
            a.h.noalias() -= a.g * b.g.transpose();
            a.h.noalias() -= b.g * a.g.transpose();
            a.h /= b.v;
          }
          a.v = q;
          --top;
          break;
        }
        case Op::kPowInt: {
          const int p = in.index;
          const double u = stack[top].v;
          // d/du u^p = p u^(p-1), d2 = p(p-1) u^(p-2), all by integer powers (exact signs).
          // Guarded so that x^0 and x^1 stay finite at u = 0 (0 * u^-1 would be NaN).
          const double d1 = p == 0 ? 0.0 : p * IntPow(u, p - 1);
          const double d2 = (p == 0 || p == 1) ? 0.0 : static_cast<double>(p) * (p - 1) * IntPow(u, p - 2);
          ApplyUnary(stack[top], IntPow(u, p), d1, d2, want_h);
          break;
        }
        case Op::kPowConst: {
          const double p = in.value;
          const double u = stack[top].v;
          ApplyUnary(stack[top], std::pow(u, p), p * std::pow(u, p - 1.0),
                     p * (p - 1.0) * std::pow(u, p - 2.0), want_h);
          break;
        }
        case Op::kPow: {
          // b^e = exp(e * log(b)), composed from the log, product and exp rules.
          Dual2& b = stack[top - 1];
          Dual2& e = stack[top];
          const double u = b.v;
          ApplyUnary(b, std::log(u), 1.0 / u, -1.0 / (u * u), want_h);
          if (want_h) {
            b.h *= e.v;
            b.h += b.v * e.h;
            b.h.noalias() += b.g * e.g.transpose();
            b.h.noalias() += e.g * b.g.transpose();
          }
          b.g = e.v * b.g + b.v * e.g;
          b.v *= e.v;
          const double ex = std::exp(b.v);
          ApplyUnary(b, ex, ex, ex, want_h);
          --top;
          break;
        }
        case Op::kExp: {
          const double ex = std::exp(stack[top].v);
          ApplyUnary(stack[top], ex, ex, ex, want_h);
          break;
        }
        case Op::kLog: {
          const double u = stack[top].v;
          ApplyUnary(stack[top], std::log(u), 1.0 / u, -1.0 / (u * u), want_h);
          break;
        }
        case Op::kSin: {
          const double u = stack[top].v;
          const double s = std::sin(u), c = std::cos(u);
          ApplyUnary(stack[top], s, c, -s, want_h);
          break;
        }
        case Op::kCos: {
          const double u = stack[top].v;
          const double s = std::sin(u), c = std::cos(u);
          ApplyUnary(stack[top], c, -s, -c, want_h);
          break;
        }
        case Op::kSqrt: {
          const double s = std::sqrt(stack[top].v);
          ApplyUnary(stack[top], s, 0.5 / s, -0.25 / (s * s * s), want_h);
          break;
        }
      }
    }
    const Dual2& r = stack[0];
    if (value) *value = r.v;
    if (gradient) *gradient = r.g;
    if (hessian) *hessian = r.h;
  }

 private:
  // One second-order stack entry.
  struct Dual2 {
    double v = 0.0;
    Eigen::VectorXd g;
    Eigen::MatrixXd h;
    void Resize(int n, bool with_h) {
      if (g.size() != n) g.resize(n);
      if (with_h && (h.rows() != n || h.cols() != n)) h.resize(n, n);
    }
  };

  // Chain rule for r = f(u) given f(u), f'(u), f''(u): r' = f' u', r'' = f' u'' + f'' u'u'^T.
  static void ApplyUnary(Dual2& a, double f, double d1, double d2, bool want_h) {
    if (want_h) {
      a.h *= d1;
      a.h.noalias() += d2 * a.g * a.g.transpose();
    }
    a.g *= d1;
    a.v = f;
  }

  // u^p for a small integer p by repeated multiplication (generic over the scalar type).
  template <class T>
  static T IntPow(const T& u, int p) {
    if (p == 0) return T(1.0);
    const int m = p < 0 ? -p : p;
    T r = u;
    for (int i = 1; i < m; ++i) r = r * u;
    if (p < 0) r = T(1.0) / r;
    return r;
  }

  // Interprets the program for a scalar type T using `stack` as scratch.
  template <class T>
  T Run(const T* x, std::vector<T>& stack) const {
    using std::cos;
    using std::exp;
    using std::log;
    using std::pow;
    using std::sin;
    using std::sqrt;
    if (program_.empty()) throw std::logic_error("hs::Expression: evaluating an unparsed expression");
    stack.resize(std::max<std::size_t>(stack.size(), static_cast<std::size_t>(max_depth_)));
    int top = -1;
    for (const Instruction& in : program_) {
      switch (in.op) {
        case Op::kConst: stack[++top] = T(in.value); break;
        case Op::kVar: stack[++top] = x[in.index]; break;
        case Op::kNeg: stack[top] = T(-stack[top]); break;
        case Op::kAdd: stack[top - 1] = T(stack[top - 1] + stack[top]); --top; break;
        case Op::kSub: stack[top - 1] = T(stack[top - 1] - stack[top]); --top; break;
        case Op::kMul: stack[top - 1] = T(stack[top - 1] * stack[top]); --top; break;
        case Op::kDiv: stack[top - 1] = T(stack[top - 1] / stack[top]); --top; break;
        case Op::kPowInt: stack[top] = IntPow(stack[top], in.index); break;
        case Op::kPowConst: stack[top] = T(pow(stack[top], in.value)); break;
        case Op::kPow:
          if constexpr (std::is_same_v<T, double>) {
            stack[top - 1] = std::pow(stack[top - 1], stack[top]);
          } else {
            // Eigen's AutoDiff has no pow(AD, AD); the identity keeps both derivatives.
            stack[top - 1] = T(exp(stack[top] * log(stack[top - 1])));
          }
          --top;
          break;
        case Op::kExp: stack[top] = T(exp(stack[top])); break;
        case Op::kLog: stack[top] = T(log(stack[top])); break;
        case Op::kSin: stack[top] = T(sin(stack[top])); break;
        case Op::kCos: stack[top] = T(cos(stack[top])); break;
        case Op::kSqrt: stack[top] = T(sqrt(stack[top])); break;
      }
    }
    return stack[0];
  }

  void ComputeMaxDepth() {
    int depth = 0;
    max_depth_ = 0;
    for (const Instruction& in : program_) {
      depth += StackEffect(in.op);
      max_depth_ = std::max(max_depth_, depth);
    }
  }

  static int StackEffect(Op op) {
    switch (op) {
      case Op::kConst:
      case Op::kVar: return 1;
      case Op::kAdd:
      case Op::kSub:
      case Op::kMul:
      case Op::kDiv:
      case Op::kPow: return -1;
      default: return 0;
    }
  }

  // Recursive-descent parser emitting postfix code. Constant subexpressions are folded as soon as
  // they are complete, so e.g. the exponent in x3^(-1.3) is a single constant when `^` is seen.
  class Parser {
   public:
    Parser(const std::string& text, int num_variables) : s_(text), n_(num_variables) {}

    std::vector<Instruction> Run() {
      ParseExpr();
      SkipSpace();
      if (pos_ != s_.size()) Fail("unexpected character '" + std::string(1, s_[pos_]) + "'");
      return std::move(code_);
    }

   private:
    // expr := term {(+|-) term}
    void ParseExpr() {
      ParseTerm();
      for (;;) {
        SkipSpace();
        if (Peek('+')) { ++pos_; ParseTerm(); EmitBinary(Op::kAdd); }
        else if (Peek('-')) { ++pos_; ParseTerm(); EmitBinary(Op::kSub); }
        else return;
      }
    }
    // term := unary {(*|/) unary}
    void ParseTerm() {
      ParseUnary();
      for (;;) {
        SkipSpace();
        if (Peek('*')) { ++pos_; ParseUnary(); EmitBinary(Op::kMul); }
        else if (Peek('/')) { ++pos_; ParseUnary(); EmitBinary(Op::kDiv); }
        else return;
      }
    }
    // unary := (-|+) unary | power   (so -x^2 == -(x^2))
    void ParseUnary() {
      SkipSpace();
      if (Peek('-')) { ++pos_; ParseUnary(); EmitNeg(); return; }
      if (Peek('+')) { ++pos_; ParseUnary(); return; }
      ParsePower();
    }
    // power := primary [^ unary]   (right-associative through unary -> power)
    void ParsePower() {
      ParsePrimary();
      SkipSpace();
      if (Peek('^')) {
        ++pos_;
        ParseUnary();
        EmitPow();
      }
    }
    // primary := NUMBER | x<k> | pi | func '(' expr ')' | '(' expr ')'
    void ParsePrimary() {
      SkipSpace();
      if (pos_ >= s_.size()) Fail("unexpected end of expression");
      const char c = s_[pos_];
      if (std::isdigit(static_cast<unsigned char>(c)) || c == '.') { ParseNumber(); return; }
      if (c == '(') {
        ++pos_;
        ParseExpr();
        Expect(')');
        return;
      }
      if (std::isalpha(static_cast<unsigned char>(c))) {
        const std::size_t start = pos_;
        while (pos_ < s_.size() && std::isalpha(static_cast<unsigned char>(s_[pos_]))) ++pos_;
        const std::string word = s_.substr(start, pos_ - start);
        if (word == "x" && pos_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[pos_]))) {
          long k = 0;
          while (pos_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[pos_]))) {
            k = k * 10 + (s_[pos_] - '0');
            if (k > 1000000) break;
            ++pos_;
          }
          if (k < 1 || k > n_) {
            pos_ = start;
            Fail("variable index out of range (problem has x1..x" + std::to_string(n_) + ")");
          }
          code_.push_back({Op::kVar, static_cast<int>(k - 1), 0.0});
          return;
        }
        if (word == "pi") { PushConst(3.14159265358979323846); return; }
        Op f;
        if (word == "exp") f = Op::kExp;
        else if (word == "log") f = Op::kLog;
        else if (word == "sin") f = Op::kSin;
        else if (word == "cos") f = Op::kCos;
        else if (word == "sqrt") f = Op::kSqrt;
        else { pos_ = start; Fail("unknown identifier '" + word + "'"); }
        SkipSpace();
        Expect('(');
        ParseExpr();
        Expect(')');
        EmitUnary(f);
        return;
      }
      Fail("unexpected character '" + std::string(1, c) + "'");
    }

    void ParseNumber() {
      // strtod would also accept "inf", hex etc.; scan the decimal form ourselves first.
      const std::size_t start = pos_;
      auto digits = [&] {
        std::size_t k = 0;
        while (pos_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[pos_]))) { ++pos_; ++k; }
        return k;
      };
      std::size_t nd = digits();
      if (pos_ < s_.size() && s_[pos_] == '.') { ++pos_; nd += digits(); }
      if (nd == 0) { pos_ = start; Fail("malformed number"); }
      if (pos_ < s_.size() && (s_[pos_] == 'e' || s_[pos_] == 'E')) {
        ++pos_;
        if (pos_ < s_.size() && (s_[pos_] == '+' || s_[pos_] == '-')) ++pos_;
        if (digits() == 0) { pos_ = start; Fail("malformed exponent in number"); }
      }
      PushConst(std::strtod(s_.substr(start, pos_ - start).c_str(), nullptr));
    }

    void PushConst(double v) { code_.push_back({Op::kConst, 0, v}); }
    bool TopIsConst(int k) const {  // the k-th entry from the top (1 = top) is a constant
      return code_.size() >= static_cast<std::size_t>(k) && code_[code_.size() - k].op == Op::kConst;
    }

    void EmitNeg() {
      if (TopIsConst(1)) { code_.back().value = -code_.back().value; return; }
      code_.push_back({Op::kNeg, 0, 0.0});
    }
    void EmitUnary(Op f) {
      code_.push_back({f, 0, 0.0});
      FoldTail(1);
    }
    void EmitBinary(Op op) {
      code_.push_back({op, 0, 0.0});
      FoldTail(2);
    }
    void EmitPow() {
      if (TopIsConst(1)) {
        // Constant exponent: pick the exact small-integer form when possible.
        const double p = code_.back().value;
        code_.pop_back();
        if (p == std::floor(p) && std::fabs(p) <= kMaxUnrolledPower) {
          code_.push_back({Op::kPowInt, static_cast<int>(p), 0.0});
        } else {
          code_.push_back({Op::kPowConst, 0, p});
        }
        FoldTail(1);
        return;
      }
      code_.push_back({Op::kPow, 0, 0.0});
      FoldTail(2);
    }
    // If the operation just emitted has only constant operands, replace it by its value
    // (computed with the same double arithmetic as run time, so folding changes no result).
    void FoldTail(int arity) {
      for (int k = 2; k <= arity + 1; ++k) {
        if (!TopIsConst(k)) return;
      }
      Expression tmp;
      tmp.program_.assign(code_.end() - (arity + 1), code_.end());
      tmp.ComputeMaxDepth();
      const double v = tmp.Evaluate<double>(nullptr);
      code_.resize(code_.size() - (arity + 1));
      PushConst(v);
    }

    void SkipSpace() {
      while (pos_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[pos_]))) ++pos_;
    }
    bool Peek(char c) const { return pos_ < s_.size() && s_[pos_] == c; }
    void Expect(char c) {
      SkipSpace();
      if (!Peek(c)) Fail(std::string("expected '") + c + "'");
      ++pos_;
    }
    [[noreturn]] void Fail(const std::string& what) const {
      throw std::runtime_error("hs::Expression::Parse: " + what + " at position " +
                               std::to_string(pos_) + " in \"" + s_ + "\"");
    }

    const std::string& s_;
    int n_;
    std::size_t pos_ = 0;
    std::vector<Instruction> code_;
  };

  std::string text_;
  int num_variables_ = 0;
  std::vector<Instruction> program_;
  int max_depth_ = 0;
};

// One Hock-Schittkowski problem: minimize objective s.t. eq == 0, ineq >= 0, lb <= x <= ub.
struct Problem {
  std::string name;
  int number = 0;
  int n = 0;
  Expression objective;
  std::vector<Expression> eq, ineq;
  std::vector<double> lb, ub;  // -/+infinity where the file has null
  std::vector<double> x0, xstar_refined;
  double fstar = 0.0, fstar_refined = 0.0;
  bool x0_feasible = false;
  double f_x0 = 0.0;
};

namespace detail {

inline const nlohmann::json& Field(const nlohmann::json& obj, const char* key,
                                   const std::string& where) {
  if (!obj.is_object() || !obj.contains(key)) {
    throw std::runtime_error("hs::LoadProblems: " + where + ": missing field '" + key + "'");
  }
  return obj.at(key);
}

// Reads a vector of n numbers; null maps to `null_value` (NaN when nulls are not allowed).
inline std::vector<double> NumberArray(const nlohmann::json& obj, const char* key, int n,
                                       double null_value, bool allow_null,
                                       const std::string& where) {
  const nlohmann::json& a = Field(obj, key, where);
  if (!a.is_array() || static_cast<int>(a.size()) != n) {
    throw std::runtime_error("hs::LoadProblems: " + where + ": field '" + key +
                             "' must be an array of " + std::to_string(n) + " numbers");
  }
  std::vector<double> v;
  v.reserve(n);
  for (const auto& e : a) {
    if (e.is_null() && allow_null) v.push_back(null_value);
    else if (e.is_number()) v.push_back(e.get<double>());
    else throw std::runtime_error("hs::LoadProblems: " + where + ": non-numeric entry in '" + key + "'");
  }
  return v;
}

inline std::vector<Expression> ExpressionArray(const nlohmann::json& obj, const char* key, int n,
                                               const std::string& where) {
  const nlohmann::json& a = Field(obj, key, where);
  if (!a.is_array()) throw std::runtime_error("hs::LoadProblems: " + where + ": '" + key + "' is not an array");
  std::vector<Expression> out;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (!a[i].is_string()) throw std::runtime_error("hs::LoadProblems: " + where + ": '" + key + "' entry is not a string");
    try {
      out.push_back(Expression::Parse(a[i].get<std::string>(), n));
    } catch (const std::runtime_error& e) {
      throw std::runtime_error("hs::LoadProblems: " + where + ": " + key + "[" + std::to_string(i) + "]: " + e.what());
    }
  }
  return out;
}

}  // namespace detail

// Loads every problem of an "hs-problems/1" file. Throws std::runtime_error on I/O errors, a wrong
// format tag, a missing/ill-typed field or an unparsable expression.
inline std::vector<Problem> LoadProblems(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("hs::LoadProblems: cannot open '" + path + "'");
  nlohmann::json root;
  try {
    in >> root;
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error("hs::LoadProblems: '" + path + "' is not valid JSON: " + e.what());
  }
  const std::string file = "'" + path + "'";
  const nlohmann::json& format = detail::Field(root, "format", file);
  if (!format.is_string() || format.get<std::string>() != "hs-problems/1") {
    throw std::runtime_error("hs::LoadProblems: " + file + ": expected format \"hs-problems/1\", got " +
                             format.dump());
  }
  const nlohmann::json& list = detail::Field(root, "problems", file);
  if (!list.is_array()) throw std::runtime_error("hs::LoadProblems: " + file + ": 'problems' is not an array");

  constexpr double kInf = std::numeric_limits<double>::infinity();
  std::vector<Problem> problems;
  for (std::size_t i = 0; i < list.size(); ++i) {
    const nlohmann::json& j = list[i];
    std::string where = file + " problem #" + std::to_string(i);
    try {
      Problem p;
      p.name = detail::Field(j, "name", where).get<std::string>();
      where = file + " problem " + p.name;
      p.number = detail::Field(j, "number", where).get<int>();
      p.n = detail::Field(j, "n", where).get<int>();
      if (p.n < 1) throw std::runtime_error("hs::LoadProblems: " + where + ": n must be positive");
      const std::string objective = detail::Field(j, "objective", where).get<std::string>();
      try {
        p.objective = Expression::Parse(objective, p.n);
      } catch (const std::runtime_error& e) {
        throw std::runtime_error("hs::LoadProblems: " + where + ": objective: " + e.what());
      }
      p.eq = detail::ExpressionArray(j, "eq", p.n, where);
      p.ineq = detail::ExpressionArray(j, "ineq", p.n, where);
      p.lb = detail::NumberArray(j, "lb", p.n, -kInf, true, where);
      p.ub = detail::NumberArray(j, "ub", p.n, kInf, true, where);
      p.x0 = detail::NumberArray(j, "x0", p.n, 0.0, false, where);
      p.xstar_refined = detail::NumberArray(j, "xstar_refined", p.n, 0.0, false, where);
      p.fstar = detail::Field(j, "fstar", where).get<double>();
      p.fstar_refined = detail::Field(j, "fstar_refined", where).get<double>();
      p.x0_feasible = detail::Field(j, "x0_feasible", where).get<bool>();
      p.f_x0 = detail::Field(j, "f_x0", where).get<double>();
      problems.push_back(std::move(p));
    } catch (const nlohmann::json::exception& e) {
      // Wrong JSON type for a field (e.g. a string where a number is expected).
      throw std::runtime_error("hs::LoadProblems: " + where + ": bad field type: " + e.what());
    }
  }
  return problems;
}

// Largest violation at x of any equality (|h|), inequality (max(0,-g)) or bound. A constraint
// that evaluates to NaN counts as infinitely violated (std::max would silently drop the NaN).
inline double MaxViolation(const Problem& p, const double* x) {
  double v = 0.0;
  auto account = [&v](double violation) {
    v = std::isnan(violation) ? std::numeric_limits<double>::infinity() : std::max(v, violation);
  };
  for (const Expression& e : p.eq) account(std::fabs(e.Evaluate(x)));
  for (const Expression& e : p.ineq) account(-e.Evaluate(x));
  for (int i = 0; i < p.n; ++i) {
    account(p.lb[i] - x[i]);
    account(x[i] - p.ub[i]);
  }
  return v;
}

}  // namespace hs
