"""Shared plumbing every layer uses: user-facing errors, atomic files and JSON, threads, progress, PNG raster,
and the numpy/torch array layer that lets one function serve both."""
