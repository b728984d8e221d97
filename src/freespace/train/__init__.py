"""Training: the collision classifiers, the segmenter and the depth network, on one engine (:mod:`.engine`:
devices, torchrun data-parallel set-up, resumable runs, checkpoints, schedules)."""
