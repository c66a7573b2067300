#!/usr/bin/env bash
# Rendered by `triform deploy render`: the fleet CA and every certificate it needs.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
"${MAKE_CERTS:-deploy/make-certs.sh}" -o "$here/certs" -s DNS:base.local router
"${MAKE_CERTS:-deploy/make-certs.sh}" -o "$here/certs" base monitor operator tb3_0 tb3_1 tb3_2 tb3_3
