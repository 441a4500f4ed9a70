/* tau_socketcan.c — raw SocketCAN socket for the native driver; see tau_socketcan.h. */
#include "tau_socketcan.h"

#include <errno.h>
#include <fcntl.h>
#include <net/if.h>
#include <poll.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>

tau_err_t tau_socketcan_open(tau_socketcan_t *s, const char *ifname)
{
    if (s == NULL || ifname == NULL) {
        return TAU_ERR_NULL;
    }
    s->fd = -1;
    s->ifindex = 0;
    s->err = 0;
    size_t n = strlen(ifname);
    if (n == 0 || n >= IF_NAMESIZE) {
        return TAU_ERR_RANGE;
    }
    int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (fd < 0) {
        s->err = errno;
        return TAU_ERR_STATE;
    }
    unsigned idx = if_nametoindex(ifname);
    if (idx == 0) {
        s->err = errno;
        close(fd);
        return TAU_ERR_STATE;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = (int)idx;
    int flags = fcntl(fd, F_GETFL, 0);
    if (flags < 0 || fcntl(fd, F_SETFL, flags | O_NONBLOCK) < 0 ||
        fcntl(fd, F_SETFD, FD_CLOEXEC) < 0 ||
        bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        s->err = errno;
        close(fd);
        return TAU_ERR_STATE;
    }
    s->fd = fd;
    s->ifindex = idx;
    return TAU_OK;
}

void tau_socketcan_close(tau_socketcan_t *s)
{
    if (s != NULL && s->fd >= 0) {
        close(s->fd);
        s->fd = -1;
    }
}

tau_err_t tau_socketcan_send(tau_socketcan_t *s, const tau_hal_can_frame_t *f)
{
    if (f->dlc > CAN_MAX_DLEN) {
        return TAU_ERR_FORMAT;
    }
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    if ((f->flags & TAU_HAL_CAN_FLAG_EXT) != 0u) {
        if (f->id > CAN_EFF_MASK) {
            return TAU_ERR_FORMAT;
        }
        cf.can_id = f->id | CAN_EFF_FLAG;
    } else {
        if (f->id > CAN_SFF_MASK) {
            return TAU_ERR_FORMAT;
        }
        cf.can_id = f->id;
    }
    if ((f->flags & TAU_HAL_CAN_FLAG_RTR) != 0u) {
        cf.can_id |= CAN_RTR_FLAG;
    }
    cf.can_dlc = f->dlc;
    memcpy(cf.data, f->data, f->dlc);
    ssize_t w = write(s->fd, &cf, sizeof cf);
    if (w != (ssize_t)sizeof cf) {
        s->err = (w < 0) ? errno : EIO;
        return TAU_ERR_STATE;
    }
    return TAU_OK;
}

tau_err_t tau_socketcan_recv(tau_socketcan_t *s, tau_hal_can_frame_t *f)
{
    struct can_frame cf;
    ssize_t r = read(s->fd, &cf, sizeof cf);
    if (r != (ssize_t)sizeof cf) {
        s->err = (r < 0 && errno != EAGAIN && errno != EWOULDBLOCK) ? errno : 0;
        return TAU_ERR_STATE;
    }
    memset(f, 0, sizeof *f);
    if ((cf.can_id & CAN_EFF_FLAG) != 0u) {
        f->flags |= TAU_HAL_CAN_FLAG_EXT;
        f->id = cf.can_id & CAN_EFF_MASK;
    } else {
        f->id = cf.can_id & CAN_SFF_MASK;
    }
    if ((cf.can_id & CAN_RTR_FLAG) != 0u) {
        f->flags |= TAU_HAL_CAN_FLAG_RTR;
    }
    if ((cf.can_id & CAN_ERR_FLAG) != 0u) {
        f->flags |= TAU_HAL_CAN_FLAG_ERR;
    }
    /* The kernel gives 0..8; the received length is passed on as is so the handler can judge it. */
    f->dlc = cf.can_dlc;
    memcpy(f->data, cf.data, (cf.can_dlc <= CAN_MAX_DLEN) ? cf.can_dlc : CAN_MAX_DLEN);
    return TAU_OK;
}

int tau_socketcan_wait(tau_socketcan_t *s, long timeout_us)
{
    struct pollfd p = { s->fd, POLLIN, 0 };
    int ms = (timeout_us <= 0) ? 0 : (int)((timeout_us + 999) / 1000);
    int r = poll(&p, 1, ms);
    if (r < 0) {
        s->err = errno;
        return -1;
    }
    return (r > 0) ? 1 : 0;
}
