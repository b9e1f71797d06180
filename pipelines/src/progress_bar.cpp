#include "progress_bar.hpp"

#include <unistd.h>

#include <algorithm>
#include <cstdio>

namespace trocar::cli {

ProgressBar::ProgressBar(std::string unit) : unit_(std::move(unit)), tty_(::isatty(STDERR_FILENO) != 0), start_(Clock::now()) {}

void ProgressBar::Update(double done, double total) {
  done_ = done, total_ = total;
  const double s = std::chrono::duration<double>(Clock::now() - start_).count();
  const double frac = total > 0 ? std::clamp(done / total, 0.0, 1.0) : 1.0;
  const int width = 30, filled = static_cast<int>(width * frac);
  const int decile = static_cast<int>(10 * frac);
  if (!tty_ && decile == last_decile_) return;
  last_decile_ = decile;
  std::fprintf(stderr, "%s[%s%s] %.1f/%.1f %s, %.1f s%s", tty_ ? "\r" : "", std::string(filled, '#').c_str(),
               std::string(width - filled, ' ').c_str(), done, total, unit_.c_str(), s, tty_ ? "" : "\n");
  std::fflush(stderr);
}

void ProgressBar::Finish() {
  if (tty_) std::fprintf(stderr, "\n");
}

}  // namespace trocar::cli
