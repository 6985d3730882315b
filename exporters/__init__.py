"""varimo.exporters: USD and glTF writers with a skinned capsule character, and headless previews
(BVH is written by ``varimo.formats.write_bvh``)."""
