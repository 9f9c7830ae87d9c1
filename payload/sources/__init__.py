"""Event sources: simulator, files, live camera (see ``base.Source``)."""
