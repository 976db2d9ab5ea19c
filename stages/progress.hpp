// progress.hpp - a progress bar on stderr for long stages: shown only when the caller asks for it
// (the CLI does when stderr is a terminal) and only once the stage has run for more than a second.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdio>
#include <mutex>
#include <string>

namespace radiosity {

class Progress {
 public:
  Progress(std::string label, uint64_t total, bool enabled)
      : label_(std::move(label)), total_(total ? total : 1), enabled_(enabled),
        start_(std::chrono::steady_clock::now()) {}
  ~Progress() {
    if (shown_) std::fprintf(stderr, "\r%-60s\r", "");
  }
  // Thread-safe; cheap when disabled.
  void advance(uint64_t k = 1) {
    uint64_t done = done_.fetch_add(k) + k;
    if (!enabled_) return;
    double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    if (elapsed < 1.0) return;
    int percent = int(100 * done / total_);
    std::lock_guard<std::mutex> lock(mutex_);
    if (percent == last_percent_) return;
    last_percent_ = percent;
    shown_ = true;
    int bar = percent * 30 / 100;
    std::fprintf(stderr, "\r%s [%.*s%*s] %3d%% %5.1fs", label_.c_str(), bar,
                 "##############################", 30 - bar, "", percent, elapsed);
    std::fflush(stderr);
  }

 private:
  std::string label_;
  uint64_t total_;
  bool enabled_;
  std::chrono::steady_clock::time_point start_;
  std::atomic<uint64_t> done_{0};
  std::mutex mutex_;
  int last_percent_ = -1;
  bool shown_ = false;
};

}  // namespace radiosity
