"""varimo.exporters: BVH, USD and glTF writers, and headless previews."""
