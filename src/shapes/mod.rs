//! Procedural household objects with part labels, and the virtual depth scanner.
