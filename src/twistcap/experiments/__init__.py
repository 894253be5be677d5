"""The paper's experiments (Section 4), as ordinary users of the library."""
