"""The installed project: both packages import, and pygame (from pygame-ce) really draws."""

import importlib

import numpy as np
import pytest


@pytest.mark.parametrize("name", ["grid", "intersection_adapt"])
def test_package_imports(name: str) -> None:
    module = importlib.import_module(name)
    assert module.__doc__


def test_pygame_draws_offscreen() -> None:
    """Guards against the pygame / pygame-ce clash: an offscreen surface must show the circle."""
    import pygame

    surface = pygame.Surface((64, 48))
    surface.fill((255, 255, 255))
    pygame.draw.circle(surface, (200, 30, 30), (32, 24), 10)
    pixels = pygame.surfarray.array3d(surface)
    assert pixels.shape == (64, 48, 3)
    assert tuple(pixels[32, 24]) == (200, 30, 30)
    assert tuple(pixels[0, 0]) == (255, 255, 255)
    assert pixels.reshape(-1, 3).std(axis=0).max() > 10
    assert np.count_nonzero((pixels == (200, 30, 30)).all(axis=2)) > 200
