// bench/fuzz/runner.cpp: the child processes. Each child solves a contiguous range of solves
// and writes one fixed-size Outcome per solve to a pipe (a write below PIPE_BUF is atomic); its
// stderr goes to a second pipe, so that an assertion message can be attached to the crash.
// A per-solve ITIMER_REAL in the child turns a hang into SIGALRM. When a child dies, the solve
// after its last result is the one that crashed or hung, and the rest of its range goes to a
// new child. Forking per batch rather than per solve: a solve takes ~1 ms, a fork about as much.
#include "runner.hpp"

#include <poll.h>
#include <signal.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <string>

namespace fuzz {
namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

void SetTimer(double seconds) {
  itimerval t{};
  t.it_value.tv_sec = static_cast<time_t>(seconds);
  t.it_value.tv_usec = static_cast<suseconds_t>((seconds - std::floor(seconds)) * 1e6);
  setitimer(ITIMER_REAL, &t, nullptr);
}

bool WriteAll(int fd, const void* data, std::size_t size) {
  const char* p = static_cast<const char*>(data);
  while (size > 0) {
    const ssize_t w = write(fd, p, size);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    p += w;
    size -= static_cast<std::size_t>(w);
  }
  return true;
}

void Annotate(const Case& c, Policy p, Outcome* o) {
  o->start_kind = static_cast<std::int8_t>(c.start_kind);
  o->padded = UsesPaddedType(c, p);
  std::snprintf(o->variant, sizeof o->variant, "%s", c.problem.variant.c_str());
}

// Solves [begin, end) in order; `emit` receives each Outcome.
template <class Emit>
void SolveRange(const RunOptions& opt, const CaseFn& case_of, const std::vector<SolveSpec>& solves,
                int begin, int end, bool timed, Emit&& emit) {
  int cached = -1;
  Case c;
  for (int i = begin; i < end; ++i) {
    const SolveSpec& s = solves[i];
    if (timed) SetTimer(opt.time_limit);
    if (s.case_index != cached) {
      c = case_of(s.case_index);
      cached = s.case_index;
    }
    if (opt.trace)
      std::printf("  -- %s/%s, start %s\n", ToString(s.driver), ToString(s.policy),
                  ToString(c.start_kind));
    const double t0 = Now();
    Outcome o = RunSolve(c, s.driver, s.policy, opt.trace);
    o.seconds = Now() - t0;
    if (timed) SetTimer(0.0);
    o.solve = i;
    Annotate(c, s.policy, &o);
    if (!emit(o)) break;
  }
}

// What a crashed child printed, short: an assertion as "File.h:line: Assertion `...' failed.",
// anything else as its last characters.
std::string CrashText(const std::string& s, std::size_t max_chars) {
  const std::size_t a = s.rfind("Assertion `");
  std::string t;
  if (a != std::string::npos) {
    const std::size_t line_start = s.rfind('\n', a);
    const std::string head = s.substr(line_start == std::string::npos ? 0 : line_start + 1);
    const std::size_t colon = head.find(": ");  // "cmc_fuzz: /path/File.h:411: function: ..."
    std::string where;
    if (colon != std::string::npos) {
      const std::size_t path_end = head.find(": ", colon + 2);
      if (path_end != std::string::npos) where = head.substr(colon + 2, path_end - colon - 2);
      const std::size_t slash = where.rfind('/');
      if (slash != std::string::npos) where = where.substr(slash + 1);
    }
    std::string what = s.substr(a);
    const std::size_t nl = what.find('\n');
    if (nl != std::string::npos) what = what.substr(0, nl);
    t = where + ": " + what;
    if (t.size() > max_chars) t.resize(max_chars);
    return t;
  }
  t = s;
  while (!t.empty() && (t.back() == '\n' || t.back() == '\r')) t.pop_back();
  if (t.size() > max_chars) t = t.substr(t.size() - max_chars);
  for (char& ch : t)
    if (ch == '\n') ch = '|';
  return t;
}

struct Child {
  pid_t pid = -1;
  int out = -1, err = -1;
  int end = 0, next = 0;  // the range left: [next, end)
  std::string buffer, err_tail;
  double last_progress = 0.0;
  bool killed = false;  // by the parent's backstop
};

}  // namespace

void RunAll(const RunOptions& opt, const CaseFn& case_of, const std::vector<SolveSpec>& solves,
            std::vector<Record>* records) {
  const int total = static_cast<int>(solves.size());
  auto store = [&](const Outcome& o) {
    if (o.solve < 0 || o.solve >= total) return;
    (*records)[o.solve].outcome = o;
    (*records)[o.solve].done = true;
  };
  if (opt.no_fork) {
    SolveRange(opt, case_of, solves, 0, total, false, [&](const Outcome& o) {
      store(o);
      return true;
    });
    return;
  }

  std::deque<std::pair<int, int>> queue;
  for (int b = 0; b < total; b += opt.batch) queue.emplace_back(b, std::min(total, b + opt.batch));
  std::vector<Child> children;
  auto spawn = [&](int begin, int end) {
    int out[2], err[2];
    if (pipe(out) != 0 || pipe(err) != 0) {
      std::perror("cmc_fuzz: pipe");
      std::exit(3);
    }
    // Unflushed parent output would otherwise be written again by the child.
    std::fflush(stdout);
    std::fflush(stderr);
    const pid_t pid = fork();
    if (pid < 0) {
      std::perror("cmc_fuzz: fork");
      std::exit(3);
    }
    if (pid == 0) {
      close(out[0]);
      close(err[0]);
      dup2(err[1], 2);
      close(err[1]);
      // Line-buffered: a trace must survive the abort it may end in.
      if (opt.trace) setvbuf(stdout, nullptr, _IOLBF, 0);
      SolveRange(opt, case_of, solves, begin, end, true, [&](const Outcome& o) {
        std::fflush(stdout);
        return WriteAll(out[1], &o, sizeof o);
      });
      std::fflush(stdout);
      _exit(0);
    }
    close(out[1]);
    close(err[1]);
    Child c;
    c.pid = pid;
    c.out = out[0];
    c.err = err[0];
    c.next = begin;
    c.end = end;
    c.last_progress = Now();
    children.push_back(c);
  };

  int finished = 0, reported = 0;
  while (!queue.empty() || !children.empty()) {
    while (static_cast<int>(children.size()) < opt.jobs && !queue.empty()) {
      spawn(queue.front().first, queue.front().second);
      queue.pop_front();
    }
    std::vector<pollfd> fds;
    std::vector<std::pair<std::size_t, bool>> owner;  // child, is the result pipe
    for (std::size_t i = 0; i < children.size(); ++i) {
      if (children[i].out >= 0) {
        fds.push_back({children[i].out, POLLIN, 0});
        owner.emplace_back(i, true);
      }
      if (children[i].err >= 0) {
        fds.push_back({children[i].err, POLLIN, 0});
        owner.emplace_back(i, false);
      }
    }
    if (!fds.empty()) poll(fds.data(), fds.size(), 500);
    // Each child's result pipe comes before its stderr in `fds`: the stderr text seen with a
    // crash then belongs to the solve after the last result read.
    for (std::size_t k = 0; k < fds.size(); ++k) {
      if (!(fds[k].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      Child& c = children[owner[k].first];
      char buf[8192];
      const ssize_t r = read(fds[k].fd, buf, sizeof buf);
      if (r < 0 && errno == EINTR) continue;
      if (owner[k].second) {
        if (r <= 0) {
          close(c.out);
          c.out = -1;
          continue;
        }
        c.buffer.append(buf, static_cast<std::size_t>(r));
        while (c.buffer.size() >= sizeof(Outcome)) {
          Outcome o;
          std::memcpy(&o, c.buffer.data(), sizeof o);
          c.buffer.erase(0, sizeof o);
          store(o);
          c.next = o.solve + 1;
          c.err_tail.clear();
          c.last_progress = Now();
          ++finished;
        }
      } else {
        if (r <= 0) {
          close(c.err);
          c.err = -1;
          continue;
        }
        c.err_tail.append(buf, static_cast<std::size_t>(r));
        if (c.err_tail.size() > 4000) c.err_tail.erase(0, c.err_tail.size() - 4000);
      }
    }
    // The parent's backstop, should a child outlive its own timer.
    for (Child& c : children) {
      if (!c.killed && Now() - c.last_progress > opt.time_limit + 30.0) {
        kill(c.pid, SIGKILL);
        c.killed = true;
      }
    }
    for (std::size_t i = 0; i < children.size();) {
      Child& c = children[i];
      if (c.out >= 0 || c.err >= 0) {
        ++i;
        continue;
      }
      int status = 0;
      while (waitpid(c.pid, &status, 0) < 0 && errno == EINTR) {
      }
      if (c.next < c.end) {  // the solve in progress when the child died
        Outcome o;
        o.solve = c.next;
        Annotate(case_of(solves[c.next].case_index), solves[c.next].policy, &o);
        const bool hang = c.killed || (WIFSIGNALED(status) && WTERMSIG(status) == SIGALRM);
        if (hang) {
          o.failures = kHang;
          std::snprintf(o.status_name, sizeof o.status_name, "HANG");
          std::snprintf(o.detail, sizeof o.detail, "no result within %.3g s", opt.time_limit);
        } else {
          o.failures = kCrash;
          if (WIFSIGNALED(status)) {
            const char* name = sigabbrev_np(WTERMSIG(status));
            std::snprintf(o.status_name, sizeof o.status_name, "SIG%s", name ? name : "?");
          } else {
            std::snprintf(o.status_name, sizeof o.status_name, "EXIT %d", WEXITSTATUS(status));
          }
          std::snprintf(o.detail, sizeof o.detail, "%s", CrashText(c.err_tail, 190).c_str());
        }
        store(o);
        ++finished;
        if (c.next + 1 < c.end) queue.emplace_front(c.next + 1, c.end);
      }
      children.erase(children.begin() + static_cast<long>(i));
    }
    if (opt.progress && finished - reported >= 500) {
      reported = finished;
      std::fprintf(stderr, "  %d / %d solves\r", finished, total);
    }
  }
  if (opt.progress) std::fprintf(stderr, "%30s\r", "");
}

}  // namespace fuzz
