# Ten agents on a sunflower disk, targets about 0.5 m apart (`triform experiment large`'s disk-10; edges and
# triplets from the targets' Delaunay triangulation, k from each distance). The runtime's ten-robot case.
name: disk-10
agents: 10
targets: [[0.1237, 0.2105], [-0.2776, -0.1453], [0.4974, -0.1157], [-0.2399, 0.4888], [-0.0744, -0.6011],
          [0.6077, 0.4264], [-0.703, 0.0968], [0.5832, -0.5941], [0.0656, 0.8786], [-0.5827, -0.645]]
