"""The 3D rig and its playback: the state machine, the Playback folder, the scene and its glTF clips."""
