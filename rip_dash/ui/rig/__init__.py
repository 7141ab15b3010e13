"""The Rig tab: a recording of the user's rig against the model, and the fit of its parameters."""
