"""zenoh ground app (``gcs-ground``): fleet picture, alert rules, journal, browser view."""
