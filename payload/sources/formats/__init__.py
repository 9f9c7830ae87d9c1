"""Event-file readers and writers, one module per format (see ``registry``)."""
