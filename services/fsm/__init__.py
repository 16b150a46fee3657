"""Landing state machine: ``core.LandingFsm`` (pure), ``policies`` (land permission), ``params.FsmParams``, and the
zenoh adapter ``service`` (``deckland run fsm``)."""
