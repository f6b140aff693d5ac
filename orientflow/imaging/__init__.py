"""Radiograph imaging: orientation and velocity from X-ray images, and synthetic radiographs."""
