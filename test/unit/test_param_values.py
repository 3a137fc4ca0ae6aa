"""dsmc_ros.params.values: parameter values as text, parsed and printed as ros2 param does."""
import math

from dsmc_ros.params.values import format_get_output, ParameterType, parse_parameter_value
from dsmc_ros.params.values import ParsedValue
import pytest

T = ParameterType


@pytest.mark.parametrize('text, expected_type, expected_value', [
    # The cases of ros2cli's ros2param/test/test_api.py.
    ('true', T.BOOL, True),
    ('false', T.BOOL, False),
    ('1', T.INTEGER, 1),
    ('0', T.INTEGER, 0),
    ('-1', T.INTEGER, -1),
    ('1.0', T.DOUBLE, 1.0),
    ('0.0', T.DOUBLE, 0.0),
    ('-1.0', T.DOUBLE, -1.0),
    ('1.1234', T.DOUBLE, 1.1234),
    ('foo', T.STRING, 'foo'),
    ('[false, true]', T.BOOL_ARRAY, [False, True]),
    ('[-1, 0, 1]', T.INTEGER_ARRAY, [-1, 0, 1]),
    ('[-1.0, 0.0, 1.0, 1.1234]', T.DOUBLE_ARRAY, [-1.0, 0.0, 1.0, 1.1234]),
    ('["foo", "bar", "buzz"]', T.STRING_ARRAY, ['foo', 'bar', 'buzz']),
    ('["foo", "bar", "buzz"', T.STRING, '["foo", "bar", "buzz"'),  # invalid YAML: text
    ('off', T.BOOL, False),  # YAML 1.1 bool
    ('!!str off', T.STRING, 'off'),
    ('[true,0.1,1]', T.STRING, '[true,0.1,1]'),  # mixed list: no parameter type
    # Further YAML semantics of rclpy 7.1.6 get_parameter_value (Jazzy's ros2 param set).
    ('yes', T.BOOL, True),
    ('0.5', T.DOUBLE, 0.5),
    # PyYAML (YAML 1.1) floats need a '.' and a signed exponent.
    ('1e3', T.STRING, '1e3'),
    ('1.0e3', T.STRING, '1.0e3'),
    ('1.0e+3', T.DOUBLE, 1000.0),
    ('3.0e-2', T.DOUBLE, 0.03),
    ('0x10', T.INTEGER, 16),
    ('"0.5"', T.STRING, '0.5'),  # quoted: a string, quotes removed
    ("'true'", T.STRING, 'true'),
    ('model_free_dsmc', T.STRING, 'model_free_dsmc'),
    ('[]', T.BOOL_ARRAY, []),  # empty list: all() of nothing, bool array as in ros2cli
    ('[0.5, 0.5]', T.DOUBLE_ARRAY, [0.5, 0.5]),
    ('[1, 0.5]', T.STRING, '[1, 0.5]'),  # ints and floats mixed: not a double array
    ('[1, true]', T.INTEGER_ARRAY, [1, 1]),  # bool is an int to Python, as in ros2cli
    ('[joint1, joint2]', T.STRING_ARRAY, ['joint1', 'joint2']),
    ('', T.STRING, ''),  # YAML null: the text
    ('null', T.STRING, 'null'),
    ('~', T.STRING, '~'),
])
def test_parse_parameter_value_like_ros2cli(text: str, expected_type: ParameterType,
                                            expected_value: object) -> None:
    parsed = parse_parameter_value(text)
    assert parsed.type == expected_type
    assert parsed.value == expected_value
    assert type(parsed.value) is type(expected_value)


@pytest.mark.parametrize('text', [
    '[[1, 2], [3, 4]]',  # nested lists: no parameter type
    '[[0.5], 0.5]',
    '[{a: 1}]',
    '{a: 1, b: 2}',  # mappings: no parameter type (rclpy 7.1.6 raises AssertionError)
    'a: 1',
    '2024-01-01',  # a YAML date (rclpy 7.1.6 raises AssertionError)
    '@foo',  # a YAML scanner error (ros2cli raises, only ParserError is caught there)
    'a: b: c',
])
def test_values_without_parameter_type_stay_text(text: str) -> None:
    assert parse_parameter_value(text) == ParsedValue(T.STRING, text)


def test_special_floats() -> None:
    assert parse_parameter_value('.inf') == ParsedValue(T.DOUBLE, math.inf)
    assert math.isnan(parse_parameter_value('.nan').value)


def test_integers_outside_int64_are_rejected() -> None:
    assert parse_parameter_value(str(2 ** 63 - 1)).value == 2 ** 63 - 1
    assert parse_parameter_value(str(-2 ** 63)).value == -2 ** 63
    with pytest.raises(ValueError, match='64-bit'):
        parse_parameter_value(str(2 ** 63))
    with pytest.raises(ValueError, match='64-bit'):
        parse_parameter_value(f'[1, {-2 ** 63 - 1}]')


def test_format_get_output_like_ros2cli() -> None:
    assert format_get_output(ParsedValue(T.DOUBLE, 0.5)) == 'Double value is: 0.5'
    assert format_get_output(ParsedValue(T.BOOL, True)) == 'Boolean value is: True'
    assert format_get_output(ParsedValue(T.INTEGER, 3)) == 'Integer value is: 3'
    assert format_get_output(ParsedValue(T.STRING, 'dsmc')) == 'String value is: dsmc'
    assert format_get_output(ParsedValue(T.DOUBLE_ARRAY, [0.5, 0.25])) == \
        'Double values are: [0.5, 0.25]'
    assert format_get_output(ParsedValue(T.STRING_ARRAY, ['a'])) == "String values are: ['a']"
    assert format_get_output(ParsedValue(T.NOT_SET, None)) == 'Parameter not set.'
    assert format_get_output(ParsedValue(T.DOUBLE, 0.5), hide_type=True) == '0.5'
