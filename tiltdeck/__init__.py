"""The installed programs' entry points (tiltdeck.launcher): above the station and the console, imported by
neither."""
