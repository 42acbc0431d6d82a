"""Scene geometry: instrument meshes, body capsules and the batched distance queries on them."""
