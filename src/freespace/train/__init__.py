"""Training: the collision classifiers, the segmenter and the depth network, on one engine (:mod:`.engine`)."""
