# A formation given by target points only: edges and triplets from a Delaunay triangulation.
name: pentagon
agents: 5
targets: [[1.0, 0.0], [0.309, 0.951], [-0.809, 0.588], [-0.809, -0.588], [0.309, -0.951]]
