"""Every figure of the project: runs, thesis figures' helpers, vision checks, calibrations, frame overlays."""
