"""Motion: the video's 3D flow (flow.npz) -> the rigid source object trajectory tau^s."""
