"""What the ego can know: LiDAR-like ray casting, visibility, detections and tracking."""
