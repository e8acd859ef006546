"""Grasp service: 6-DoF parallel-jaw grasps with calibrated scores on point clouds or meshes,
and the paper's top-down-cone ranking (``scgrasp.ranking``, shared with the orchestrator)."""
