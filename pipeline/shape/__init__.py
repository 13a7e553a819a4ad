"""Shape: silhouettes of drawings and their inflation into closed, textured meshes."""

from pipeline.shape.image_io import load_image, load_mask
from pipeline.shape.inflate import InflatedMesh, inflate
from pipeline.shape.silhouette import mask_iou, silhouette_from_rgba

__all__ = ["InflatedMesh", "inflate", "load_image", "load_mask", "mask_iou", "silhouette_from_rgba"]
