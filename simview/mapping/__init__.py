"""Building the instance map from the robot's own posed RGB-D frames (docs/mapping.md).

``fusion`` fuses the frames into a coloured TSDF (Open3D's scalable volume) and extracts the
mesh; ``planes`` takes the structural surfaces (floor, ceiling, walls) apart; ``segment``
over-segments the rest by a graph segmentation on normals and colour and merges the pieces into
objects; ``build`` writes the result in the HM3D layout; ``match`` scores a built map against the
ground-truth scene.
"""
