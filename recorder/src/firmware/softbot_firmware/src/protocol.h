/* The wire protocol shared by the firmware and the host (docs/serial-protocol.md).
 *
 * Frame on the wire:  COBS( type:u8 seq:u16 body... crc16:u16 ) 0x00
 * All integers are little-endian. The CRC (crc16.h) covers type, seq and body.
 * Host->device seq is the command id, echoed in the reply; device->host seq counts
 * every frame the device sent, so the host sees lost frames as gaps. */
#ifndef SOFTBOT_PROTOCOL_H
#define SOFTBOT_PROTOCOL_H

#define PROTO_VERSION 1u
#define FW_VERSION "1.0.0"
#define PROTO_BAUD 1000000UL /* exact on a 16 MHz AVR with U2X: 0 % error */

#define N_CHAMBERS 7u
#define N_VALVES 14u /* valve index = (chamber - 1) * 2 + valve */
#define VALVE_INLET 0u
#define VALVE_EXHAUST 1u

#define FRAME_MAX_PAYLOAD 64u /* type + seq + body + crc, before COBS */
#define FRAME_HEADER 3u
#define FRAME_CRC 2u
#define FRAME_MAX_ENCODED (FRAME_MAX_PAYLOAD + 2u)

/* Hard limits compiled into the firmware: a configuration cannot exceed them. */
#define FW_MAX_PULSE_MS 1000u
#define FW_MAX_INFLATE_MS 5000u
#define FW_MIN_HEARTBEAT_MS 50u
#define FW_MAX_HEARTBEAT_MS 2000u
#define FW_MAX_PULSES 32u
#define FW_MAX_EPISODES 4u
#define FW_STATUS_PERIOD_US 100000UL
/* Defaults until CONFIGURE: the safest settings. */
#define FW_DEFAULT_HEARTBEAT_MS 500u
#define FW_DEFAULT_MAX_PULSE_MS 100u
#define FW_DEFAULT_MAX_INFLATE_MS 2000u

/* Commands, host -> device. */
#define CMD_HELLO 0x01u      /* u16 host protocol version */
#define CMD_CONFIGURE 0x02u  /* see device.c, 15 bytes */
#define CMD_STREAM 0x03u     /* u8 on */
#define CMD_PULSE 0x04u      /* u8 chamber, u8 valve, u64 at_us, u32 duration_us */
#define CMD_EPISODE 0x05u    /* u8 chamber, u64 at_us, u32 duration_us */
#define CMD_VALVE 0x06u      /* u8 chamber, u8 valve, u8 open */
#define CMD_PUMP 0x07u       /* u8 on */
#define CMD_HEARTBEAT 0x08u  /* empty */
#define CMD_PREINFLATE 0x09u /* u16 fill_ms, u16 target_counts (0: timed only) */
#define CMD_ALL_OFF 0x0Au    /* empty: close every valve, pump off, clear the schedule */
#define CMD_CONDITION 0x0Bu  /* u8 contact, u8 n, n x (u8 chamber, u16 diameter_um) */

/* Telemetry and replies, device -> host. */
#define TLM_ACK 0x80u        /* u8 cmd type, u16 cmd seq */
#define TLM_NACK 0x81u       /* u8 cmd type, u16 cmd seq, u8 error, u16 detail */
#define TLM_HELLO 0x82u      /* u16 cmd seq, u16 version, ... (first 4 bytes never change) */
#define TLM_HEARTBEAT 0x83u  /* u16 cmd seq, u64 t_us */
#define TLM_IMU 0x90u        /* u32 sample seq, u32 t_us, i16 ax ay az gx gy gz */
#define TLM_PRESSURE 0x91u   /* u32 sample seq, u32 t_us, u8 mask, u16 x 7 */
#define TLM_FORCE 0x92u      /* u32 sample seq, u32 t_us, i32 counts */
#define TLM_VALVE 0x93u      /* u32 t_us, u8 chamber, u8 valve, u8 open, u8 cause */
#define TLM_EPISODE 0x94u    /* u64 t_us, u8 chamber, u8 phase */
#define TLM_STATUS 0x95u     /* u64 t_us, u16 valves, u8 pump, u8 flags, u16 rx_bad, u16 tx_dropped, u8 pending */
#define TLM_FAULT 0x96u      /* u32 t_us, u8 code, u8 chamber, u16 detail */
#define TLM_PREINFLATED 0x97u /* u32 t_us, u8 reached mask */

/* NACK error codes. */
#define ERR_LENGTH 1u
#define ERR_UNKNOWN 2u
#define ERR_CHAMBER 3u
#define ERR_VALVE 4u
#define ERR_PULSE_TOO_LONG 5u
#define ERR_SCHEDULE_FULL 6u
#define ERR_IN_PAST 7u
#define ERR_CONFIG 8u
#define ERR_IMU 9u
#define ERR_OVERLAP 10u
#define ERR_NOT_READY 11u
#define ERR_BUSY 12u
#define ERR_VERSION 13u
#define ERR_TRIPPED 14u

/* Fault codes (TLM_FAULT). */
#define FAULT_HEARTBEAT 1u
#define FAULT_INFLATE_LIMIT 2u
#define FAULT_PRESSURE_LIMIT 3u
#define FAULT_IMU 4u
#define FAULT_RX_OVERFLOW 5u

/* Why a valve moved (TLM_VALVE cause). */
#define CAUSE_SCHEDULE 0u
#define CAUSE_COMMAND 1u
#define CAUSE_SAFETY 2u
#define CAUSE_PREINFLATE 3u

/* Episode phases (TLM_EPISODE). */
#define EPISODE_START 0u
#define EPISODE_END 1u
#define EPISODE_ABORTED 2u

/* Capability bits (TLM_HELLO). */
#define CAP_PRESSURE 0x01u
#define CAP_FORCE 0x02u
#define CAP_EMULATOR 0x04u /* host build: conditions are applied by the simulator */

/* Status flags (TLM_STATUS). */
#define FLAG_STREAMING 0x01u
#define FLAG_TRIPPED 0x02u
#define FLAG_PREINFLATING 0x04u
#define FLAG_CONFIGURED 0x08u

#endif
