# A request to the running supervisor. Service `ServiceNames::ctl`.
uint32 contract_version
# A `CtlCommand` as `u32`.
uint32 command
# Process name, NUL-padded UTF-8.
uint8[512] process
# Config file (absolute), or the fault as RON, NUL-padded UTF-8.
uint8[512] path
# Program to run instead of the project's own binary, NUL-padded UTF-8 (empty: default).
uint8[512] program
# For `CtlCommand::Drive`, the operator's command.
qv_msgs/OperatorCommand drive
