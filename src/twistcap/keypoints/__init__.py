"""2D body keypoints: keypoint sets and their map to the model, detectors, OpenPose files,
triangulation, and the keypoint constraints of the tracker."""
