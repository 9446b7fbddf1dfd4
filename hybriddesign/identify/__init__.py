"""Parameter fits: a parameter the thesis omits fitted to a figure it reports (:mod:`.fitting`)."""
