"""Bodies in space: rotations (numpy and torch alike), skeletons with forward kinematics, BVH files,
left-right mirroring and the project's humanoid skeleton."""
