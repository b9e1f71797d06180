#pragma once

#include <chrono>
#include <string>

namespace trocar::cli {

/// A progress bar on stderr: redrawn in place on a terminal, one line per 10 % otherwise.
class ProgressBar {
 public:
  explicit ProgressBar(std::string unit);
  void Update(double done, double total);
  void Finish();

 private:
  using Clock = std::chrono::steady_clock;
  std::string unit_;
  bool tty_;
  Clock::time_point start_;
  int last_decile_ = -1;
  double done_ = 0.0, total_ = 0.0;
};

}  // namespace trocar::cli
