"""Bad configuration gets a clear error naming the key; nothing runs half-configured."""

import pytest

from pam_control.core.errors import ConfigError
from pam_control.core.config.scenario import load_dict, load_scenario


def _err(overrides, spec='case1_sin'):
    with pytest.raises(ConfigError) as info:
        load_scenario(spec, overrides)
    return info.value


@pytest.mark.parametrize('override,key,words', [
    (['controller.gains.c1=-1.0'], 'controller.gains.c1', 'out of range'),
    (['controller.gains.c1=0'], 'controller.gains.c1', 'out of range'),
    (['controller.gains.c1=.nan'], 'controller.gains.c1', 'NaN'),
    (['controller.gains.c1=abc'], 'controller.gains.c1', 'expected a number'),
    (['controller.gains.c1=true'], 'controller.gains.c1', 'expected a number'),
    (['controller.gains.cl=1.0'], 'controller.gains.cl', 'unknown key'),
    (['sim.control_rate=0.0'], 'sim.control_rate', 'out of range'),
    (['sim.continuous_step=-0.001'], 'sim.continuous_step', 'out of range'),
    (['sim.substeps=1.5'], 'sim.substeps', 'expected an integer'),
    (['plant.u_M=.inf'], 'plant.u_M', 'must be finite'),
    (['controller.robust.d_term=sgn'], 'controller.robust.d_term', 'not one of'),
    (['controller.adaptation.eta_rho=1.0'], 'controller.adaptation.eta_rho', 'no law'),
    (['controller.initial.theta_hat0=1.0'], 'controller.initial.theta_hat0', 'no law'),
    (['plant.x0=[1.0]'], 'plant.x0', 'list of 2'),
    (['reference.kind=square'], 'reference.kind', 'not one of'),
    (['controller.b0=eq9'], 'controller.b0_source', 'physical'),
    (['controller.b0_source=value', 'controller.b0=plant'], 'controller.b0', 'needs a number'),
])
def test_bad_values_name_the_key(override, key, words):
    e = _err(override)
    assert e.key == key
    assert words in str(e)


def test_missing_required_keys():
    data = load_dict('case1_sin')
    del data['plant']['linear']['d2']
    with pytest.raises(ConfigError, match=r'plant\.linear\.d2: missing required key'):
        load_scenario(data)
    data = load_dict('case1_sin')
    del data['reference']
    with pytest.raises(ConfigError, match='reference: missing'):
        load_scenario(data)
    data = load_dict('case1_sin')
    data['plant']['model'] = 'physical'
    with pytest.raises(ConfigError, match='plant.physical: missing required section'):
        load_scenario(data)


def test_integers_are_accepted_for_floats_and_overrides_apply():
    sc = load_scenario('case1_sin', ['controller.gains.c1=2', 'sim.duration=1'])
    assert sc.controller.gains.c1 == 2.0 and isinstance(sc.controller.gains.c1, float)


def test_extends_and_kind_switch(tmp_path):
    f = tmp_path / 'mine.yaml'
    f.write_text('extends: case1_sin\nreference: {kind: exp, amplitude: 0.3}\n')
    sc = load_scenario(str(f))
    assert sc.name == 'mine' and sc.reference.amplitude == 0.3
    assert load_scenario('case1_exp').controller.gains.ck1 == 5.0


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match='cannot read'):
        load_scenario(str(tmp_path / 'nope.yaml'))
    bad = tmp_path / 'bad.yaml'
    bad.write_text('plant: [1, 2\n')
    with pytest.raises(ConfigError, match='invalid YAML'):
        load_scenario(str(bad))
    with pytest.raises(ConfigError, match='unknown scenario'):
        load_scenario('case9')


@pytest.mark.parametrize('scenario,override,source,b0', [
    ('case1_sin', [], 'plant', 2.0),                           # the linear plant's own
    ('case1_sin', ['controller.b0=3.0'], 'value', 3.0),        # a number alone selects it
    ('case1_sin', ['controller.b0=3'], 'value', 3.0),
    ('physical_sin', ['controller.b0=eq9'], 'eq9', 5.09193),  # the word is a b0_source
    ('physical_sin', ['controller.b0_source=eq9'], 'eq9', 5.09193),   # explicit source wins
    ('physical_sin', ['controller.b0_source=value', 'controller.b0=50.0'], 'value', 50.0),
])
def test_b0_source_and_number(scenario, override, source, b0):
    from pam_control.core.config.scenario import resolve_b0
    sc = load_scenario(scenario, override)
    assert sc.controller.b0_source == source
    assert resolve_b0(sc) == pytest.approx(b0, rel=1e-5)


def test_the_theta_hat_1_variant():
    from pam_control.core.config.scenario import variant_overrides
    sc = load_scenario('case1_sin', variant_overrides(['theta_hat_1']))
    assert sc.controller.initial.d1_hat == sc.controller.initial.d2_hat == 1.0
    assert load_scenario('case1_sin').controller.initial.d1_hat == 0.2     # the default stays
    with pytest.raises(ConfigError, match='variant'):
        variant_overrides(['theta_hat_2'])
