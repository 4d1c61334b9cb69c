//! Rebuilding a run from its bag.
