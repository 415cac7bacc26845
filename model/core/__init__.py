"""Shared plumbing every layer uses: user-facing errors, Unity's humanoid bone names, the face's VRM expression
names, atomic files and JSON, threads, progress, PNG raster, and the numpy/torch array layer that lets one function
serve both."""
