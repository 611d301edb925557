"""Free ROS domain detection from the kernel's UDP tables."""

import socket

import pytest

from microflu_common.domains import (bound_udp_ports, domains_in_use, free_domain_id)

TABLE = """  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid
   0: 00000000:1CE8 00000000:0000 07 00000000:00000000 00:00000000 00000000     0
   1: 0100007F:1DE7 00000000:0000 07 00000000:00000000 00:00000000 00000000     0
   2: 00000000:0035 00000000:0000 07 00000000:00000000 00:00000000 00000000     0
"""


def test_ports_from_a_kernel_table(tmp_path):
    (tmp_path / "udp").write_text(TABLE)
    ports = bound_udp_ports([tmp_path / "udp", tmp_path / "missing"])
    assert ports == {0x1CE8, 0x1DE7, 53}
    # 7400 is domain 0's discovery port; 7655 = 7400 + 250 + 5 is in domain 1's block
    assert domains_in_use(ports) == {0, 1}


def test_first_free_candidate_from_the_offset():
    assert free_domain_id(range(1, 6), 0, in_use={1, 2}) == 3
    assert free_domain_id(range(1, 6), 3, in_use={4, 5}) == 1  # wraps
    assert free_domain_id([7, 8], 1, in_use={7, 8}) == 8         # all busy: the offset's
    with pytest.raises(ValueError, match="no candidate"):
        free_domain_id([], 0, in_use=set())


def test_a_socket_bound_in_a_domain_block_makes_it_busy():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for domain in range(200, 232):
            try:
                sock.bind(("127.0.0.1", 7400 + 250 * domain + 123))
                break
            except OSError:
                continue
        assert domain in domains_in_use(bound_udp_ports())
        assert free_domain_id([domain, domain], 0) == domain  # busy, but the only one
        other = next(d for d in range(100, 233) if d not in domains_in_use(bound_udp_ports()))
        assert free_domain_id([domain, other], 0) == other
    finally:
        sock.close()
