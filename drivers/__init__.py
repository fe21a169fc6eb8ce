"""Device drivers: bytes and frames to typed, timestamped readings. Each takes an open transport."""
