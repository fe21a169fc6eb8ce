"""The fleet, station side: record bundles and the upload to the office (docs/fleet.md)."""
