"""Identification: the plant and the wall fitted to traces logged on the arm (output error,
Levenberg-Marquardt on exact forward-mode Jacobians through the hybrid plant), with their
intervals, and synthetic traces of a known arm. Above the batches: it runs the closed loop,
the open-loop plant and batched scans of both."""
