"""Bodies in space: rotations (numpy and torch alike), skeletons with forward kinematics, BVH files,
left-right mirroring, the project's humanoid skeleton, skeleton maps and retargeting (to humanoid bones, and a clip
from one skeleton onto another)."""
