#pragma once

#include <pthread.h>

namespace trocar::control {

/// A mutex with priority inheritance (PTHREAD_PRIO_INHERIT), for state shared between the
/// SCHED_FIFO planner threads and ordinary threads (the camera, the main thread's stop test).
/// With a plain mutex, an ordinary thread preempted while holding the lock blocks the 200 Hz
/// loop for as long as any middle-priority thread (the 20 Hz map ray-cast, perception) runs:
/// the classic priority inversion. Here the holder runs at the highest waiter's priority until
/// it unlocks. BasicLockable and Lockable, so std::lock_guard works; never throws (the control
/// path does not): if the attribute cannot be set it falls back to an ordinary mutex.
class PiMutex {
 public:
  PiMutex() noexcept {
    pthread_mutexattr_t a;
    pthread_mutexattr_init(&a);
    inherits_ = pthread_mutexattr_setprotocol(&a, PTHREAD_PRIO_INHERIT) == 0 && pthread_mutex_init(&m_, &a) == 0;
    if (!inherits_) pthread_mutex_init(&m_, nullptr);
    pthread_mutexattr_destroy(&a);
  }
  ~PiMutex() { pthread_mutex_destroy(&m_); }
  PiMutex(const PiMutex&) = delete;
  PiMutex& operator=(const PiMutex&) = delete;

  void lock() noexcept { pthread_mutex_lock(&m_); }
  void unlock() noexcept { pthread_mutex_unlock(&m_); }
  bool try_lock() noexcept { return pthread_mutex_trylock(&m_) == 0; }

  /// Whether the mutex was made with priority inheritance (false only if the system refused it).
  [[nodiscard]] bool inherits_priority() const noexcept { return inherits_; }

 private:
  pthread_mutex_t m_;
  bool inherits_ = false;
};

}  // namespace trocar::control
