# The supervisor's answer.
# 1: done; 0: refused or failed (the reason is in `text`).
uint32 ok
uint32 pad
# JSON for `status`, a message otherwise; NUL-padded UTF-8.
uint8[4096] text
