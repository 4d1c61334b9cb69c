#!/usr/bin/env bash
# Makes an SROS2-style DDS Security keystore for one scenario with openssl:
#
#   launch_scripts/make_keystore.sh DIR SCENARIO [--agents N] [--domain D]
#
#   DIR/public/ca.cert.pem         the CA (identity and permissions CA at once, as SROS2)
#   DIR/private/ca.key.pem         its key (keep it off the robots)
#   DIR/enclaves/<node>/           one per node: riskshare_sim and every agent
#       cert.pem key.pem           the node's identity (CN=<node>), signed by the CA
#       identity_ca.cert.pem permissions_ca.cert.pem   copies of the CA certificate
#       governance.p7s             signed governance (same for every node)
#       permissions.p7s            signed permissions of this node only
#
# Start the nodes with `--keystore DIR` (riskshare built with `--features security`);
# each node uses DIR/enclaves/<its name>. The permissions encode the topic graph:
#   an agent publishes only its own cmd_vel, risk and spec, and reads every odom and
#   spec and /clock;
#   the simulator publishes every odom, /clock, every cmd_vel_applied and /diagnostics
#   (its own view of each step), and reads every cmd_vel, risk, spec;
# plus what every ROS 2 node needs (rosout, parameter_events, ros_discovery_info, its
# own parameter services). The governance refuses unauthenticated participants and
# encrypts data and metadata on the riskshare topics.
set -euo pipefail
set -f  # topic patterns contain `*`: never glob them against files

usage() { sed -n '2,20p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2; }
if [[ $# -lt 2 || "$1" == "-h" || "$1" == "--help" ]]; then usage; exit 2; fi
dir="$1"; scenario="$2"; shift 2
agents=""; domain=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --agents) agents="${2:?--agents needs a value}"; shift 2 ;;
    --domain) domain="${2:?--domain needs a value}"; shift 2 ;;
    *) echo "make_keystore.sh: unknown option $1" >&2; usage; exit 2 ;;
  esac
done
command -v openssl >/dev/null || { echo "make_keystore.sh: openssl not found" >&2; exit 2; }
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
sim="${RISKSHARE_BIN:-$here/../target/release}/riskshare-sim"
[[ -x "$sim" ]] || { echo "make_keystore.sh: $sim not found; run 'cargo build --release'" >&2; exit 2; }
list=(--scenario "$scenario" --list-agents)
[[ -n "$agents" ]] && list+=(--agents "$agents")
names="$("$sim" "${list[@]}")" || { echo "make_keystore.sh: cannot read the agents of $scenario" >&2; exit 2; }
if [[ -n "$domain" ]]; then domains="<id>$domain</id>"; else domains="<id_range><min>0</min><max>232</max></id_range>"; fi

mkdir -p "$dir/public" "$dir/private" "$dir/enclaves"
ca_cert="$dir/public/ca.cert.pem"; ca_key="$dir/private/ca.key.pem"
if [[ ! -f "$ca_cert" ]]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$ca_key" -out "$ca_cert" -days 3650 -subj "/CN=riskshare_ca" 2>/dev/null
  chmod 600 "$ca_key"
fi

gov_xml="$dir/private/governance.xml"
cat > "$gov_xml" <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>$domains</domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
sign() { openssl smime -sign -text -in "$1" -out "$2" -signer "$ca_cert" -inkey "$ca_key"; }
sign "$gov_xml" "$dir/private/governance.p7s"

topics() { local t; for t in "$@"; do printf '          <topic>%s</topic>\n' "$t"; done; }

# permissions NODE "PUBLISHED..." "SUBSCRIBED..." (space-separated DDS topic names)
permissions() {
  local node="$1" pubs="$2" subs="$3"
  cat <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="$node">
      <subject_name>CN=$node</subject_name>
      <validity>
        <not_before>2020-01-01T00:00:00</not_before>
        <not_after>2100-01-01T00:00:00</not_after>
      </validity>
      <allow_rule>
        <domains>$domains</domains>
        <publish>
          <topics>
$(topics $pubs)
          </topics>
        </publish>
        <subscribe>
          <topics>
$(topics $subs)
          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
}

enclave() {
  local node="$1" pubs="$2" subs="$3" e="$dir/enclaves/$1"
  mkdir -p "$e"
  openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$e/key.pem" -out "$e/req.pem" -subj "/CN=$node" 2>/dev/null
  openssl x509 -req -in "$e/req.pem" -CA "$ca_cert" -CAkey "$ca_key" -CAcreateserial \
    -days 3650 -out "$e/cert.pem" 2>/dev/null
  rm -f "$e/req.pem"
  chmod 600 "$e/key.pem"
  cp "$ca_cert" "$e/identity_ca.cert.pem"
  cp "$ca_cert" "$e/permissions_ca.cert.pem"
  cp "$dir/private/governance.p7s" "$e/governance.p7s"
  permissions "$node" "$pubs" "$subs" > "$e/permissions.xml"
  sign "$e/permissions.xml" "$e/permissions.p7s"
}

# What every ROS 2 node (ros2-client) uses besides the riskshare topics.
ros_common="ros_discovery_info rt/rosout rt/parameter_events"
services() { echo "rq/$1/* rr/$1/*"; }

enclave riskshare_sim "rt/*/odom rt/clock rt/*/cmd_vel_applied rt/diagnostics rt/riskshare/markers $ros_common $(services riskshare_sim)" \
  "rt/*/cmd_vel rt/*/risk rt/*/spec rt/clock $ros_common $(services riskshare_sim)"
count=0
while IFS= read -r name; do
  [[ -z "$name" ]] && continue
  enclave "$name" "rt/$name/cmd_vel rt/$name/risk rt/$name/spec $ros_common $(services "$name")" \
    "rt/*/odom rt/*/spec rt/clock $ros_common $(services "$name")"
  count=$((count + 1))
done <<< "$names"
echo "make_keystore.sh: keystore $dir with $count agents and riskshare_sim" >&2
