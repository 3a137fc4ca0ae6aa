"""Parameter values as text, the way `ros2 param set/get` read and show them (no rclpy).

`parse_parameter_value` guesses the parameter type of a command-line value like ros2cli's
`get_parameter_value` (rclpy 7.1.6 `rclpy.parameter.get_parameter_value`, which `ros2 param set`
of Jazzy uses): the text is read with `yaml.safe_load`; a bool, int or float becomes that type;
a list whose items are all bools, all ints, all floats or all strings becomes the array of that
type (an empty list is a bool array, as in ros2cli: `all()` of nothing is true); a YAML string
becomes a string; anything else, a mixed or nested list included, stays the original text as a
string. The remote node then decides whether it accepts the type.

Deliberate differences from ros2cli, all for input on which ros2cli raises a traceback:
text that is not YAML at all (any `yaml.YAMLError`, not only `ParserError`, e.g. ``@foo`` or
``a: b: c``) and YAML values that are no parameter type (mappings, dates, binary) stay the
original text as a string; integers outside int64 are rejected with `ValueError`.

The type codes are those of rcl_interfaces/msg/ParameterType, so `ParsedValue.type` can be put
into a ParameterValue message as is.
"""
from __future__ import annotations

from dataclasses import dataclass
import enum
from typing import Final, Union

import yaml

INT64_MIN: Final = -2 ** 63
INT64_MAX: Final = 2 ** 63 - 1

ScalarValue = Union[bool, int, float, str]
PythonValue = Union[None, ScalarValue, list[bool], list[int], list[float], list[str], bytes]


class ParameterType(enum.IntEnum):
    """The constants of rcl_interfaces/msg/ParameterType."""

    NOT_SET = 0
    BOOL = 1
    INTEGER = 2
    DOUBLE = 3
    STRING = 4
    BYTE_ARRAY = 5
    BOOL_ARRAY = 6
    INTEGER_ARRAY = 7
    DOUBLE_ARRAY = 8
    STRING_ARRAY = 9


#: Field of rcl_interfaces/msg/ParameterValue that holds the value of each type.
VALUE_FIELDS: Final = {
    ParameterType.BOOL: 'bool_value',
    ParameterType.INTEGER: 'integer_value',
    ParameterType.DOUBLE: 'double_value',
    ParameterType.STRING: 'string_value',
    ParameterType.BYTE_ARRAY: 'byte_array_value',
    ParameterType.BOOL_ARRAY: 'bool_array_value',
    ParameterType.INTEGER_ARRAY: 'integer_array_value',
    ParameterType.DOUBLE_ARRAY: 'double_array_value',
    ParameterType.STRING_ARRAY: 'string_array_value',
}

#: Labels of `ros2 param get` (ros2param/verb/get.py).
GET_LABELS: Final = {
    ParameterType.NOT_SET: 'Parameter not set.',
    ParameterType.BOOL: 'Boolean value is:',
    ParameterType.INTEGER: 'Integer value is:',
    ParameterType.DOUBLE: 'Double value is:',
    ParameterType.STRING: 'String value is:',
    ParameterType.BYTE_ARRAY: 'Byte values are:',
    ParameterType.BOOL_ARRAY: 'Boolean values are:',
    ParameterType.INTEGER_ARRAY: 'Integer values are:',
    ParameterType.DOUBLE_ARRAY: 'Double values are:',
    ParameterType.STRING_ARRAY: 'String values are:',
}

#: Type names of `ros2 param list --param-type` (ros2param.api.get_parameter_type_string).
TYPE_NAMES: Final = {
    ParameterType.NOT_SET: 'not set',
    ParameterType.BOOL: 'boolean',
    ParameterType.INTEGER: 'integer',
    ParameterType.DOUBLE: 'double',
    ParameterType.STRING: 'string',
    ParameterType.BYTE_ARRAY: 'byte array',
    ParameterType.BOOL_ARRAY: 'boolean array',
    ParameterType.INTEGER_ARRAY: 'integer array',
    ParameterType.DOUBLE_ARRAY: 'double array',
    ParameterType.STRING_ARRAY: 'string array',
}


@dataclass(frozen=True)
class ParsedValue:
    """A parameter value with its type, ready for an rcl_interfaces ParameterValue."""

    type: ParameterType  # noqa: A003 (the field of rcl_interfaces ParameterValue it fills)
    value: PythonValue


def _check_int64(value: int, text: str) -> int:
    if not INT64_MIN <= value <= INT64_MAX:
        raise ValueError(f'{value} in {text!r} is outside the range of a 64-bit integer.')
    return value


def parse_parameter_value(text: str) -> ParsedValue:
    """Return the parameter type and value that `ros2 param set` would send for `text`.

    Raises:
        ValueError: An integer (or an item of an integer list) does not fit in int64.
    """
    try:
        loaded = yaml.safe_load(text)
    except yaml.YAMLError:
        return ParsedValue(ParameterType.STRING, text)
    # bool before int: bool is a subclass of int.
    if isinstance(loaded, bool):
        return ParsedValue(ParameterType.BOOL, loaded)
    if isinstance(loaded, int):
        return ParsedValue(ParameterType.INTEGER, _check_int64(loaded, text))
    if isinstance(loaded, float):
        return ParsedValue(ParameterType.DOUBLE, loaded)
    if isinstance(loaded, str):
        return ParsedValue(ParameterType.STRING, loaded)
    if isinstance(loaded, list):
        if all(isinstance(item, bool) for item in loaded):
            return ParsedValue(ParameterType.BOOL_ARRAY, list(loaded))
        # As in ros2cli, bools count as ints here ([1, true] is an integer array [1, 1]).
        if all(isinstance(item, int) for item in loaded):
            return ParsedValue(ParameterType.INTEGER_ARRAY,
                               [_check_int64(int(item), text) for item in loaded])
        if all(isinstance(item, float) for item in loaded):
            return ParsedValue(ParameterType.DOUBLE_ARRAY, list(loaded))
        if all(isinstance(item, str) for item in loaded):
            return ParsedValue(ParameterType.STRING_ARRAY, list(loaded))
    # Mixed or nested lists, mappings, null, dates, ...: no parameter type; send the text.
    return ParsedValue(ParameterType.STRING, text)


def parsed_from_message(message: object) -> ParsedValue:
    """Return the type and Python value of an rcl_interfaces/msg/ParameterValue message.

    Arrays become lists; an unknown type code raises `ValueError`.
    """
    try:
        parameter_type = ParameterType(message.type)
    except ValueError:
        raise ValueError(f'Unknown parameter type {message.type!r}.') from None
    if parameter_type == ParameterType.NOT_SET:
        return ParsedValue(parameter_type, None)
    value = getattr(message, VALUE_FIELDS[parameter_type])
    if parameter_type in (ParameterType.BOOL, ParameterType.INTEGER, ParameterType.DOUBLE,
                          ParameterType.STRING):
        return ParsedValue(parameter_type, value)
    return ParsedValue(parameter_type, list(value))


def parameter_value(message: object) -> PythonValue:
    """Return the value of an rcl_interfaces/msg/ParameterValue as plain Python (None if unset).

    Works on rclpy messages and on messages decoded by rosbags alike (NumPy arrays and
    scalars become lists of Python numbers); an unknown type code gives None.
    """
    try:
        value = parsed_from_message(message).value
    except ValueError:
        return None
    if isinstance(value, list):
        return [item.item() if hasattr(item, 'item') else item for item in value]
    return value.item() if hasattr(value, 'item') else value


def format_get_output(value: ParsedValue, hide_type: bool = False) -> str:
    """Return what `ros2 param get` prints for `value`.

    Arrays are shown as Python lists (``[0.5, 0.5]``), which `parse_parameter_value` reads
    back; ros2cli prints the message's ``array('d', [0.5, 0.5])`` instead.
    """
    if value.type == ParameterType.NOT_SET:
        return 'None' if hide_type else GET_LABELS[ParameterType.NOT_SET]
    shown = list(value.value) if isinstance(value.value, (list, tuple, bytes)) else value.value
    if hide_type:
        return str(shown)
    return f'{GET_LABELS[value.type]} {shown}'
