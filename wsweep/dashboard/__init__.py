"""``wsweep dashboard``: a read-only web view of the service (:mod:`.app`), what it draws (:mod:`.views`),
and its one way to the service (:mod:`.source`)."""
