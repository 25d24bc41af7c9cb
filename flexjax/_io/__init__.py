"""Files and progress: atomic writers, path checks, fingerprints, folder locks, the progress line
and parameters to and from JSON."""
