/* tau_socketcan.h — Linux SocketCAN transport for the native (simulated) driver.
 *
 * A raw CAN socket (PF_CAN, SOCK_RAW, CAN_RAW) bound to one named interface (vcan0, can0, ...),
 * non-blocking, classic CAN frames only. Frames are converted to and from the HAL's
 * tau_hal_can_frame_t, so a native HAL's tau_hal_can_send/receive can delegate to these.
 * The socket does not receive its own frames (CAN_RAW_RECV_OWN_MSGS stays off, the kernel
 * default) nor error frames (no error mask is set).
 */
#ifndef TAU_SOCKETCAN_H
#define TAU_SOCKETCAN_H

#include "tau/tau_err.h"
#include "tau/tau_hal.h"

typedef struct {
    int fd;           /* socket, -1 when closed */
    unsigned ifindex; /* interface index */
    int err;          /* errno of the last failure (0 if none) */
} tau_socketcan_t;

/* Open a raw CAN socket on interface `ifname`. TAU_ERR_NULL, TAU_ERR_RANGE (name empty or too
 * long), TAU_ERR_STATE (no such interface, no AF_CAN in the kernel, bind failed; s->err holds the
 * errno). On error s->fd is -1. */
tau_err_t tau_socketcan_open(tau_socketcan_t *s, const char *ifname);

/* Close the socket (idempotent). */
void tau_socketcan_close(tau_socketcan_t *s);

/* Queue one frame: TAU_OK, TAU_ERR_FORMAT (dlc > 8, id too wide), TAU_ERR_STATE (TX queue full
 * or the socket failed; s->err holds the errno). Never blocks. */
tau_err_t tau_socketcan_send(tau_socketcan_t *s, const tau_hal_can_frame_t *f);

/* Take one received frame: TAU_OK, or TAU_ERR_STATE when none is waiting (or on a socket error,
 * with s->err set). Never blocks. */
tau_err_t tau_socketcan_recv(tau_socketcan_t *s, tau_hal_can_frame_t *f);

/* Wait up to timeout_us for a frame to be readable: 1 readable, 0 timeout, -1 error. */
int tau_socketcan_wait(tau_socketcan_t *s, long timeout_us);

#endif /* TAU_SOCKETCAN_H */
