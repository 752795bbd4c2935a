//! Benchmarks of the bench; see BENCHMARKS.md.
