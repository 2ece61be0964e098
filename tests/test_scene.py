"""The Scene (refdem.model.scene): its per-contact-kind tables are fields, computed once."""

import dataclasses

import numpy as np
import pytest

from refdem.model.scene import ContactKind, contact_tables, scene_from_configs, side_wall_kind

from .simhelpers import small_config


def full_scene():
    cfg = small_config(n_cavities=3, model="full")
    return scene_from_configs([cfg, cfg.replace(**{"cavities.radius": 0.04})], cfg.time_step())


def test_the_tables_hold_each_kind_s_constants():
    scene = full_scene()
    G = scene.n_groups
    assert G == 6
    for name in ("type_k", "type_c", "type_mu", "type_m_t", "type_r_j"):
        assert getattr(scene, name).shape == (2 + G,), name
    assert scene.type_k[ContactKind.PAIR] == scene.k_pp
    assert scene.type_k[ContactKind.FLAT_WALL] == scene.k_flat
    np.testing.assert_array_equal(scene.type_k[side_wall_kind(np.arange(G))], scene.k_side)
    np.testing.assert_array_equal(scene.type_c[side_wall_kind(np.arange(G))], scene.c_side)
    assert scene.type_c[ContactKind.PAIR] == scene.c_pp and scene.type_c[ContactKind.FLAT_WALL] == scene.c_flat
    assert scene.type_mu[0] == scene.mu_pp and np.all(scene.type_mu[1:] == scene.mu_pw)
    assert scene.type_m_t[0] == scene.m_t_pp and np.all(scene.type_m_t[1:] == scene.m_t_pw)
    assert scene.type_r_j[0] == scene.r and np.all(scene.type_r_j[1:] == 0.0)
    # the two cavity radii give two side-wall constants, the flat walls one
    assert len(set(scene.k_side)) == 2


def test_replace_computes_the_tables_again_and_stale_tables_are_refused():
    scene = full_scene()
    one = scene.replace(cavity_radius=scene.cavity_radius[4:5], lid_height=scene.lid_height[4:5],
                        group_system=np.zeros(1, np.int64), k_side=scene.k_side[4:5],
                        c_side=scene.c_side[4:5])
    assert one.type_k.shape == (3,) and one.type_k[ContactKind.SIDE_WALL] == scene.k_side[4]
    assert one.type_k[ContactKind.SIDE_WALL] != scene.k_side[0]
    with pytest.raises(ValueError, match=r"Scene.type_k = .* is not allowed: it must be"):
        dataclasses.replace(scene, k_side=2.0 * scene.k_side)
    # a change that leaves the constants alone keeps equal tables, by either way
    for other in (scene.replace(dt=scene.dt / 2), dataclasses.replace(scene, dt=scene.dt / 2)):
        for name, table in contact_tables(**{n: getattr(scene, n) for n in
                                             ("r", "k_pp", "c_pp", "mu_pp", "m_t_pp", "k_flat",
                                              "c_flat", "mu_pw", "m_t_pw", "k_side",
                                              "c_side")}).items():
            np.testing.assert_array_equal(getattr(other, name), table)


def test_support_memo_is_a_field_that_copies_do_not_share():
    scene = full_scene()
    u, du = scene.support(0.01)
    again = scene.support(0.01)
    assert again[0] is u and again[1] is du                 # the memo of the last t
    copy = scene.replace(dt=scene.dt)
    assert copy._support_memo == []                          # a copy starts its own
    np.testing.assert_array_equal(copy.support(0.01)[0], u)
    assert "_support_memo" not in repr(scene)
