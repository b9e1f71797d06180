#pragma once

/// Counts the heap allocations (global operator new) made by the calling thread between Start and
/// Stop. Link alloc_counter.cpp, which replaces the global operator new of the test binary.
namespace trocar::test {
void StartCountingAllocations();
long StopCountingAllocations();  ///< Returns the count since Start.
}  // namespace trocar::test
