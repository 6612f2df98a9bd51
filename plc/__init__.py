"""Pure PLC scan logic: IEC 61131-3 function blocks, the S7-200 SMART process image and the two
controllers. No I/O, threads, wall clock, asyncio or numpy: time comes in as integer ms."""
