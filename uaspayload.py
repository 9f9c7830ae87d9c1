"""MAVProxy's loader looks for ``MAVProxy.modules.mavproxy_<name>`` then ``<name>``: this
top-level shim makes ``module load uaspayload`` find ``gcs_plugin.mavproxy_uaspayload``."""

from gcs_plugin.mavproxy_uaspayload import UasPayloadModule, init

__all__ = ["UasPayloadModule", "init"]
